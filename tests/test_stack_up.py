"""``shadowgt up`` survives its workers and leaves no process behind (issue 26, item 5).

The test runs ``shadowgt up`` itself: a real redis-server (started by ``up``), two real workers,
the real API on a free loopback port. It SIGKILLs the worker that is rendering a chunk, checks
that ``up`` says so and restarts it while Redis, the API and the other worker run on, and that
the job still finishes (its chunk found abandoned and retried). Then it stops ``up`` with SIGINT
while a chunk renders and checks that no process ``up`` ever had below it is left.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time

import httpx

from shadowgt.stack import STOP_GRACE_S
from tests.conftest import make_request
from tests.proctree import cmdline, descendants
from tests.stack import ROOT, free_port, wait_for
from worker.worker import ABANDONED_CHUNK_BOUND_S

# One POV-Ray at a time, two frames each: a 24-frame chunk takes several seconds, so kills land mid-chunk.
SLOW = {"SHADOWGT_RENDER_PROCESSES": "1", "SHADOWGT_FRAMES_PER_PROCESS": "2", "SHADOWGT_MASK_SUNS_PER_FRAME": "1"}
JOB = make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:47:00", "step_s": 60},
                   output={"mask_method": "exact", "images": True})  # 48 frames: two chunks
LONG = make_request(time={"start": "2012-06-23T10:00:00", "end": "2012-06-23T18:31:40", "step_s": 20},
                    camera={"width_px": 1280, "height_px": 960}, output={"mask_method": "exact", "images": True})
"""1,536 frames, chunks of 96: a chunk renders well past STOP_GRACE_S, so stopping cannot wait for it, and
each POV-Ray run lasts seconds (a horse waiting on POV-Ray touches no Redis, so Redis stopping would
not end it either)."""


def _start_time(pid: int) -> str | None:
    fields = _stat(pid)
    return None if fields[0] in ("Z", "X") else fields[19]  # field 22: start time; None for a zombie


class TreeWatch(threading.Thread):
    """Every process seen below ``pid`` while it runs: {(pid, start time): command line}."""

    def __init__(self, pid: int):
        super().__init__(daemon=True)
        self.pid, self.seen, self.done = pid, {}, threading.Event()

    def run(self):
        while not self.done.is_set():
            for p in descendants(self.pid):
                st = _start_time(p)
                if st is not None:
                    self.seen.setdefault((p, st), " ".join(cmdline(p))[:160])
            time.sleep(0.1)

    def left(self) -> dict:
        """Those still alive (same pid, same start time: not a reused pid)."""
        return {k: v for k, v in self.seen.items() if _start_time(k[0]) == k[1]}


def _stat(pid: int) -> list[str]:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rpartition(")")[2].split()
    except OSError:
        return ["X", "-1", "-1"]


def workers_of(up_pid: int) -> dict[int, list[int]]:
    """{worker pid: its work horses} of ``up``'s workers. A horse is a python child of the worker that
    leads its own process group (RQ's ``os.setpgrp``); RQ's scheduler process stays in the worker's."""
    out = {}
    for p in children(up_pid):
        if cmdline(p)[1:3] == ["-m", "worker"]:
            out[p] = [c for c in children(p) if cmdline(c)[1:3] == ["-m", "worker"] and int(_stat(c)[2]) == c]
    return out


def children(pid: int) -> list[int]:
    return [p for p in descendants(pid) if int(_stat(p)[1]) == pid]


def test_up_restarts_a_killed_worker_and_stops_without_leftovers(tmp_path):
    port = free_port()
    env = {k: v for k, v in os.environ.items() if k != "REDIS_URL"}
    env.update(SLOW, SHADOWGT_DATA_DIR=str(tmp_path / "data"), PYTHONPATH=str(ROOT))
    log_path = tmp_path / "up.log"
    up = subprocess.Popen([sys.executable, "-m", "shadowgt.cli", "up", "--workers", "2", "--port", str(port)],
                          env=env, cwd=ROOT, stdout=open(log_path, "wb"), stderr=subprocess.STDOUT,
                          start_new_session=True)
    watch = TreeWatch(up.pid)
    watch.start()
    base = f"http://127.0.0.1:{port}"
    log = lambda: log_path.read_text(errors="replace")  # noqa: E731
    report = {"test": "test_up_restarts_a_killed_worker_and_stops_without_leftovers"}
    try:
        def healthy():
            try:
                return httpx.get(f"{base}/healthz", timeout=2).json()["workers_by_sandbox"]["bwrap"] == 2
            except (httpx.HTTPError, KeyError, ValueError):
                assert up.poll() is None, log()
                return False

        wait_for(healthy, 120, what="up's API and two workers")
        job = httpx.post(f"{base}/v1/jobs", json=JOB, timeout=30).json()
        url = base + job["status_url"]
        wait_for(lambda: httpx.get(url).json()["frames_done"] >= 2, 120, interval_s=0.05, what="the first frames")
        busy = wait_for(lambda: [w for w, kids in workers_of(up.pid).items() if kids], 30, interval_s=0.05,
                        what="a worker with a work horse")
        victim = busy[0]
        others = set(workers_of(up.pid)) - {victim}
        os.kill(victim, signal.SIGKILL)
        killed_at = time.monotonic()

        m = wait_for(lambda: re.search(rf"(worker \d) \(pid {victim}\) exited with status -9 \(SIGKILL\) after \d+ s; "
                                       rf"restarting it in 1 s \(at [0-9:]+\)", log()), 30, what="up to say so")
        m2 = wait_for(lambda: re.search(rf"{m.group(1)} restarted \(pid (\d+)\)", log()), 30, what="the restart")
        restart_s = time.monotonic() - killed_at
        new = int(m2.group(1))
        assert set(workers_of(up.pid)) == others | {new}, workers_of(up.pid)  # the other worker ran on
        assert up.poll() is None and "stopping" not in log()
        st = wait_for(lambda: (lambda s: s if s["status"] in ("finished", "failed") else None)(httpx.get(url).json()),
                      ABANDONED_CHUNK_BOUND_S + 240, what="the job to finish after the kill")
        assert st["status"] == "finished" and st["frames_done"] == 48 and st["frames_failed"] == 0, st
        report.update(restart_s=round(restart_s, 2), kill_to_job_finished_s=round(time.monotonic() - killed_at, 2))

        # Stopped while a chunk renders: the work horse (a group of its own) and its POV-Rays go too.
        job2 = httpx.post(f"{base}/v1/jobs", json=LONG, timeout=30).json()
        wait_for(lambda: httpx.get(base + job2["status_url"]).json()["frames_done"] >= 1, 120, interval_s=0.05,
                 what="the second job's first frames")
        wait_for(lambda: any(workers_of(up.pid).values()), 30, interval_s=0.05, what="a busy work horse")
        time.sleep(0.3)  # the tree watch sees the horse and its POV-Ray
        stop_at = time.monotonic()
        up.send_signal(signal.SIGINT)
        assert up.wait(timeout=STOP_GRACE_S + 30) == 0, log()
        report["stop_s"] = round(time.monotonic() - stop_at, 2)
        assert "stopping" in log()
        seen = list(watch.seen.values())
        assert any(c.startswith(sys.executable + " -m worker") for c in seen)
        assert any("redis-server" in c for c in seen) and any("-m service" in c for c in seen)
        left = watch.left()
        report.update(processes_seen=len(seen), left=list(left.values()))
        print("\n" + json.dumps(report))
        assert not left, f"left behind after up stopped: {left}"
    finally:
        watch.done.set()
        if up.poll() is None:
            os.killpg(up.pid, signal.SIGKILL)
            up.wait(timeout=10)
        for (pid, st) in list(watch.left()):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
