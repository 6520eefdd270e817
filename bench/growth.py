"""How a job's size weighs on the stack: 1k, 10k, 100k and 1M frames (issue 15 item 4).

For each size, through a real stack (redis-server, one worker, the API as a uvicorn process),
one mask-only job with a small image (32 × 24 px) is posted; the worker renders a sample of it
for a few seconds, the rest stays queued and is canceled. Measured: the POST, a status GET, a
page of 1,000 and of 10,000 frames from the middle of the table, the whole table streamed, the
cancel, Redis memory of the job (its keys plus its chunks on the queue), and the peak RSS of the
API and of the worker (its work horses included) while each job is posted, rendered and read.

The million-frame job is a year (2013) every 30 s inside a daily window of 00:00-22:49
(999,370 frames); the others are that many consecutive 30 s steps; one more is the whole year
every 30 s with ``skip_night`` (529,355 frames, the night dropped by the sun at the POST). A last figure: the results
of a million frames all recorded (a separate Redis, no worker), to bound Redis for a finished job.

Run: ``PYTHONPATH=. python3 bench/growth.py [--json docs/growth.json]`` (a few minutes).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import threading
import time
from datetime import datetime, timedelta
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import httpx  # noqa: E402
import psutil  # noqa: E402
import redis  # noqa: E402

from bench.common import log, machine_info, md_table, publish, scratch  # noqa: E402
from bench.stack import Stack  # noqa: E402

BASE = {
    "location": {"latitude_deg": 20.57, "longitude_deg": -100.37, "elevation_m": 1857,
                 "timezone": "America/Mexico_City", "north_reference": "true"},
    "camera": {"position_m": [2.0, -3.0, 1.6], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 50,
               "width_px": 32, "height_px": 24},
    "scene": {"ground": {"color": [0.6, 0.6, 0.6]},
              "objects": [{"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 0.15, "height_m": 1.0,
                           "color": [0.9, 0.8, 0.2]}]},
    "output": {"mask_method": "exact", "images": False},
}
SIZES = [1_000, 10_000, 100_000, 1_000_000, -1]
SAMPLE_S = 8.0
"""How long the worker renders each job before it is canceled."""


YEAR_SKIP_NIGHT = -1
"""Size code of one more job: the whole year 2013 every 30 s with ``skip_night`` (529,355 frames)."""


def job_for(n: int) -> dict:
    req = json.loads(json.dumps(BASE))
    if n == YEAR_SKIP_NIGHT:
        req["time"] = {"start": "2013-01-01T00:00:00", "end": "2013-12-31T23:59:30", "step_s": 30, "skip_night": True}
    elif n >= 1_000_000:
        req["time"] = {"start": "2013-01-01T00:00:00", "end": "2013-12-31T23:59:30", "step_s": 30,
                       "daily_window": ["00:00", "22:49"]}
    else:
        start = datetime(2013, 6, 21, 6, 0, 0)
        req["time"] = {"start": start.isoformat(), "end": (start + timedelta(seconds=30 * (n - 1))).isoformat(),
                       "step_s": 30}
    return req


class RssPeak:
    """Peak RSS (MiB) of the API and of the worker with its children, sampled every 50 ms."""

    def __init__(self, api_pid: int, worker_pid: int):
        self.api = psutil.Process(api_pid)
        self.worker = psutil.Process(worker_pid)
        self.reset()
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def reset(self) -> None:
        self.api_peak = 0.0
        self.worker_peak = 0.0
        self.horse_peak = 0.0

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            try:
                self.api_peak = max(self.api_peak, self.api.memory_info().rss / 2**20)
                self.worker_peak = max(self.worker_peak, self.worker.memory_info().rss / 2**20)
                for ch in self.worker.children(recursive=False):
                    try:
                        if "povray" not in ch.name():
                            self.horse_peak = max(self.horse_peak, ch.memory_info().rss / 2**20)
                    except psutil.Error:
                        pass
            except psutil.Error:
                pass

    def stop(self) -> None:
        self._stop.set()
        self._t.join()


def timed(fn, repeat: int = 1) -> tuple[float, object]:
    """Median wall time (ms) of ``repeat`` calls, and the last call's result."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - t0) * 1000)
    return statistics.median(times), out


def job_redis_bytes(r: redis.Redis, job_id: str) -> int:
    keys = list(r.scan_iter(f"shadowgt:job:{job_id}*")) + list(r.scan_iter(f"rq:job:{job_id}-*"))
    return sum(r.memory_usage(k) or 0 for k in keys)


def measure(stack: Stack, rss: RssPeak, n: int) -> dict:
    c = httpx.Client(base_url=stack.api, timeout=600)
    r = redis.Redis.from_url(stack.redis_url)
    req = job_for(n)
    rss.reset()
    post_ms, resp = timed(lambda: c.post("/v1/jobs", json=req))
    resp.raise_for_status()
    job = resp.json()
    url = job["status_url"]
    total = c.get(url).json()["frames_total"]
    queued = sum(1 for i in r.lrange("rq:queue:shadowgt-render", 0, -1) if i.decode().startswith(job["id"]))
    time.sleep(SAMPLE_S)  # the worker renders a sample meanwhile
    status_ms, st = timed(lambda: c.get(url).json(), repeat=20)
    mid = max(0, total // 2 - 500)
    page_ms, page = timed(lambda: c.get(f"{url}/frames", params={"offset": mid, "limit": 1000}), repeat=10)
    assert page.status_code == 200 and int(page.headers["x-total-count"]) == total
    page10k_ms, page10k = timed(lambda: c.get(f"{url}/frames", params={"offset": mid, "limit": 10_000}), repeat=3)
    assert page10k.status_code == 200

    def stream() -> int:
        size = 0
        with c.stream("GET", f"{url}/frames") as s:
            for block in s.iter_bytes():
                size += len(block)
        return size

    stream_ms, stream_bytes = timed(stream)
    redis_b = job_redis_bytes(r, job["id"])
    cancel_ms, canceled = timed(lambda: c.delete(url).json())
    assert canceled["status"] == "canceled"
    time.sleep(1.0)
    done = c.get(url).json()["frames_done"]
    out = {
        "job": "a year, skip_night" if n == YEAR_SKIP_NIGHT else ("a year, daily window" if n >= 1_000_000 else
                                                                  f"{n:,} steps of 30 s"),
        "frames": total, "post_ms": post_ms, "chunks_queued_at_post": queued, "status_ms": status_ms,
        "page_1000_ms": page_ms, "page_10000_ms": page10k_ms, "stream_ms": stream_ms,
        "stream_mib": stream_bytes / 2**20, "cancel_ms": cancel_ms, "frames_rendered": done,
        "sample_frames_per_s": st["frames_done"] / SAMPLE_S, "redis_mib": redis_b / 2**20,
        "api_rss_mib": rss.api_peak, "worker_rss_mib": rss.worker_peak, "horse_rss_mib": rss.horse_peak,
    }
    # Let the canceled job's queued chunks drain (they skip) before the next size.
    deadline = time.monotonic() + 120
    while r.llen("rq:queue:shadowgt-render") and time.monotonic() < deadline:
        time.sleep(0.2)
    return out


def million_results_recorded() -> dict:
    """Redis memory of a million frames' results, every one recorded (as a finished job has them)."""
    import shutil
    import subprocess

    from bench.stack import free_port
    from shadowgt.queue import JobQueue, encode_frame_result, errors_key, job_key, new_job_id, results_key

    port = free_port()
    with scratch() as d:
        proc = subprocess.Popen([shutil.which("redis-server"), "--port", str(port), "--save", "", "--appendonly", "no",
                                 "--dir", str(d)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            conn = redis.Redis(port=port)
            for _ in range(100):
                try:
                    conn.ping()
                    break
                except redis.RedisError:
                    time.sleep(0.1)
            base = conn.info("memory")["used_memory"]
            q = JobQueue(conn, chunks_ahead=0)
            job_id = new_job_id()
            n = 1_000_000
            q.create(job_id, job_for(n), n, owner="f" * 32)
            t0 = time.perf_counter()
            pipe = conn.pipeline(transaction=False)
            rec = q._record
            for i in range(n):
                failed = i % 1000 == 999  # one frame in a thousand failed, with POV-Ray's words
                st = "failed" if failed else "done"
                rec(keys=[job_key(job_id), results_key(job_id), errors_key(job_id)],
                    args=[i, 2 if failed else 1, encode_frame_result(st, 0 if failed else 1234, None, 900),
                          "Parse Error: a typical POV-Ray message of about sixty characters" if failed else "", 900],
                    client=pipe)
                if i % 10_000 == 9_999:
                    pipe.execute()
            pipe.execute()
            record_s = time.perf_counter() - t0
            st = q.summary(job_id)
            assert st.frames_done + st.frames_failed == n, (st.frames_done, st.frames_failed)
            used = conn.info("memory")["used_memory"] - base
            return {"frames": n, "redis_mib": used / 2**20, "record_s": record_s,
                    "bytes_counted": st.bytes_written}
        finally:
            proc.terminate()
            proc.wait(timeout=10)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the figures here")
    ap.add_argument("--sizes", type=int, nargs="*", default=SIZES)
    args = ap.parse_args(argv)
    rows = []
    with scratch() as d, Stack(d, workers=1, extra_env={"SHADOWGT_RENDER_PROCESSES": "4"}) as stack:
        api_pid = stack.procs[-1].pid
        worker_pid = stack.procs[0].pid
        rss = RssPeak(api_pid, worker_pid)
        try:
            for n in args.sizes:
                log(f"{n} frames")
                rows.append(measure(stack, rss, n))
                log(json.dumps(rows[-1]))
        finally:
            rss.stop()
    log("a million results recorded")
    full = million_results_recorded()
    log(json.dumps(full))
    result = {"machine": machine_info(), "sizes": rows, "million_recorded": full}
    headers = ["job", "frames", "POST ms", "chunks queued", "status ms", "page 1k ms", "page 10k ms", "whole table s (MiB)",
               "cancel ms", "Redis MiB", "API RSS MiB", "worker RSS MiB", "horse RSS MiB", "rendered"]
    table = [[r["job"], f"{r['frames']:,}", f"{r['post_ms']:.0f}", r["chunks_queued_at_post"], f"{r['status_ms']:.1f}",
              f"{r['page_1000_ms']:.0f}", f"{r['page_10000_ms']:.0f}",
              f"{r['stream_ms'] / 1000:.2f} ({r['stream_mib']:.1f})", f"{r['cancel_ms']:.0f}",
              f"{r['redis_mib']:.2f}", f"{r['api_rss_mib']:.0f}", f"{r['worker_rss_mib']:.0f}",
              f"{r['horse_rss_mib']:.0f}", r["frames_rendered"]] for r in rows]
    # Section G of docs/BENCHMARKS.md is written by hand from this table.
    publish(result, json_path=args.json,
            printed=md_table(headers, table) + f"\n\nA million frames' results all recorded: {full['redis_mib']:.1f} MiB "
                    f"of Redis ({full['record_s']:.0f} s to record them through the Lua script, pipelined).")


if __name__ == "__main__":
    main()
