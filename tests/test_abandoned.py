"""A dead worker's chunk is retried within the bound, always, and says so (issue 26, item 6).

Real redis-server, real workers and POV-Ray, on a machine made busy on purpose: one CPU hog a
core for the whole test (the run that went wrong had a load of 15–40). Worker A renders the
victim job's only chunk; worker B is busy with a long chunk of another job. A is killed with
SIGKILL mid-chunk, and its work horse and the horse's POV-Rays die with it: B, still busy with
its own chunk, must find the abandoned one and put it back on the queue within
``ABANDONED_CHUNK_BOUND_S``, and log it.
Also: a chunk a worker took off the queue but died before starting is retried within the bound.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

import psutil
import pytest
from rq import Queue, Worker
from rq.job import Job

from shadowgt.queue import CHUNK_RETRIES, RENDER_QUEUE, chunk_id
from tests.conftest import make_request
from tests.stack import wait_for
from worker.worker import ABANDONED_CHUNK_BOUND_S, INTERMEDIATE_GRACE_S, MAINTENANCE_INTERVAL_S, POLL_S

SLOW = {"SHADOWGT_RENDER_PROCESSES": "1", "SHADOWGT_FRAMES_PER_PROCESS": "2", "SHADOWGT_MASK_SUNS_PER_FRAME": "1"}
VICTIM = make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:23:00", "step_s": 60},
                      camera={"width_px": 320, "height_px": 240}, output={"mask_method": "exact", "images": True})
"""24 frames: one chunk."""
LONG = make_request(time={"start": "2012-06-23T10:00:00", "end": "2012-06-23T18:31:40", "step_s": 20},
                    camera={"width_px": 640, "height_px": 480}, output={"mask_method": "exact", "images": True})
"""1,536 daylight frames: chunks of 96, each minutes of one POV-Ray at a time."""


@pytest.fixture()
def busy_machine():
    """One busy loop a core, at the test's own priority, for as long as the test runs."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(os.cpu_count() or 2)]
    yield len(hogs)
    for h in hogs:
        h.kill()
        h.wait()


def gone(p: psutil.Process) -> bool:
    try:
        return not p.is_running() or p.status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def current_job(conn, w: Worker) -> str | None:
    found = Worker.find_by_key(w.key, connection=conn)
    return found.get_current_job_id() if found else None


def rq_worker_of(conn, pid: int) -> Worker:
    return wait_for(lambda: next((w for w in Worker.all(connection=conn) if w.pid == pid), None), 120,
                    what=f"worker {pid} to register")


def test_an_abandoned_chunk_is_requeued_within_the_bound_while_the_only_worker_is_busy(
        stack, redis_server, busy_machine):
    client, worker, data, tmp = stack
    conn = redis_server.client()
    # Two idle workers; whichever takes the victim's chunk is A, the other (B) then takes the long
    # job's first chunk at once.
    procs = {p.pid: p for p in (worker(**SLOW), worker(**SLOW))}
    rq_workers = [rq_worker_of(conn, pid) for pid in procs]
    victim_job = client.post("/v1/jobs", json=VICTIM).json()
    victim_chunk = chunk_id(victim_job["id"], 0)
    a_rq = wait_for(lambda: next((w for w in rq_workers if current_job(conn, w) == victim_chunk), None), 120,
                    interval_s=0.05, what="a worker to take the victim's chunk")
    (b_rq,) = [w for w in rq_workers if w.name != a_rq.name]
    long_job = client.post("/v1/jobs", json=LONG).json()
    long_chunk = chunk_id(long_job["id"], 0)
    wait_for(lambda: current_job(conn, b_rq) == long_chunk, 60, interval_s=0.05, what="B to take the long chunk")
    wait_for(lambda: client.get(victim_job["status_url"]).json()["frames_done"] >= 2, 180, interval_s=0.05,
             what="the victim's first frames")
    a = procs[a_rq.pid]
    assert current_job(conn, a_rq) == victim_chunk, "the victim's chunk ended before the kill"

    # SIGKILL the worker alone: its work horse (a process group of its own) and the horse's
    # POV-Rays must die with it, not finish the chunk unseen while the retry renders it again.
    # (RQ's scheduler, also A's child, stays in A's process group: the horse leads its own.)
    horses = [p for p in psutil.Process(a.pid).children() if os.getpgid(p.pid) == p.pid]
    assert len(horses) == 1, horses
    below = horses + horses[0].children(recursive=True)
    os.kill(a.pid, signal.SIGKILL)
    killed_at = time.monotonic()
    a.wait(timeout=10)
    wait_for(lambda: all(gone(p) for p in below), 10, what="A's horse and its POV-Rays to die with it")
    try:
        os.killpg(a.pid, signal.SIGKILL)  # what A left in its own group (RQ's scheduler), as `shadowgt up` does
    except ProcessLookupError:
        pass
    load_at_kill = os.getloadavg()[0]

    def requeued():
        job = Job.fetch(victim_chunk, connection=conn)
        if job.retries_left < CHUNK_RETRIES:
            # Whom B is busy with at the moment the chunk is back: its own long chunk.
            return time.monotonic() - killed_at, current_job(conn, b_rq)
        return None

    latency_s, b_busy_with = wait_for(requeued, ABANDONED_CHUNK_BOUND_S + 180, interval_s=0.1,
                                      what="the abandoned chunk to be re-queued")
    pattern = (rf"worker {b_rq.name}: chunk {victim_chunk} \(job {victim_job['id']}, frames 0-23\) found abandoned: "
               rf"its worker {a_rq.name} missed its heartbeat \(\d+ s late\); re-queued \({CHUNK_RETRIES - 1} retries left\)")
    log = lambda: (tmp / "worker.log").read_text(errors="replace")  # noqa: E731
    try:
        line = wait_for(lambda: re.search(pattern, log()), 10, what="the log line")
    except AssertionError:
        line = None
    long_state = client.get(long_job["status_url"]).json()
    report = {"test": "test_an_abandoned_chunk_is_requeued_within_the_bound_while_the_only_worker_is_busy",
              "cpu_hogs": busy_machine, "load_average_1min_at_kill": round(load_at_kill, 1),
              "kill_to_requeue_s": round(latency_s, 2), "bound_s": ABANDONED_CHUNK_BOUND_S,
              "finder_busy_with": "the long job's chunk" if b_busy_with == long_chunk else b_busy_with,
              "long_job_frames_done_at_requeue": long_state["frames_done"], "log_line": line and line.group(0)}
    print("\n" + json.dumps(report))
    assert b_busy_with == long_chunk, "B was not busy with its own chunk when it found the abandoned one"
    assert latency_s <= ABANDONED_CHUNK_BOUND_S, report
    assert line, log()[-3000:]
    # The retry finishes the victim once B is free (the long job is canceled to free it sooner).
    client.delete(long_job["status_url"])
    st = wait_for(lambda: (lambda s: s if s["status"] in ("finished", "failed") else None)(
        client.get(victim_job["status_url"]).json()), 300, what="the victim to finish")
    assert st["status"] == "finished" and st["frames_done"] == 24, st


def test_a_chunk_taken_but_never_started_is_requeued_within_the_bound(stack, redis_server):
    """A worker that dies between taking a chunk off the queue and starting it leaves the chunk in
    RQ's intermediate list, outside the started registry (RQ itself waits a minute for these)."""
    client, worker, data, tmp = stack
    conn = redis_server.client()
    job = client.post("/v1/jobs", json=make_request()).json()  # 11 frames: one chunk
    queue = Queue(RENDER_QUEUE, connection=conn)
    # What a worker's dequeue does (LMOVE to the intermediate list) before a SIGKILL. (A retention
    # sweep may be queued ahead of the chunk: the chunk itself is moved.)
    taken = chunk_id(job["id"], 0)
    assert conn.lrem(queue.key, 1, taken) == 1
    conn.rpush(queue.intermediate_queue_key, taken)
    taken_at = time.monotonic()
    worker()
    wait_for(lambda: Job.fetch(taken, connection=conn).retries_left < CHUNK_RETRIES,
             ABANDONED_CHUNK_BOUND_S + 60, interval_s=0.1, what="the chunk to be re-queued")
    latency_s = time.monotonic() - taken_at
    st = wait_for(lambda: (lambda s: s if s["status"] in ("finished", "failed") else None)(
        client.get(job["status_url"]).json()), 120, what="the job to finish")
    assert st["status"] == "finished", st
    print(f"\ntaken, never started: re-queued {latency_s:.1f} s later")
    log = wait_for(lambda: (lambda t: t if "never started it" in t else None)(
        (tmp / "worker.log").read_text(errors="replace")), 10, what="the log line")
    assert re.search(rf"chunk {taken} \(job {job['id']}, frames 0-10\) found abandoned: taken off "
                     r"the queue by a worker that never started it; re-queued", log), log[-2000:]
    # Two cleanings INTERMEDIATE_GRACE_S apart, the first at the worker's start (+ its start-up).
    assert latency_s <= 2 * (MAINTENANCE_INTERVAL_S + POLL_S) + INTERMEDIATE_GRACE_S, latency_s
