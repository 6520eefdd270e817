"""Faults against real processes: nothing accepted is lost, nothing counted twice."""

from __future__ import annotations

import io
import json
import os
import time
import zipfile
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import psutil
import pytest
from PIL import Image
from rq import Worker
from rq.job import Job

from shadowgt.pipeline import FRAME_ATTEMPTS
from shadowgt.queue import CHUNK_RETRIES, chunk_frames_for
from tests.analytic import assert_exact_mask, reference_masks
from tests.conftest import make_request
from tests.stack import kill_worker_tree, stop_process, wait_for
from worker.worker import ABANDONED_CHUNK_BOUND_S

def write_fault_report(report: dict) -> None:
    """Keep a fault run's figures as JSON where SHADOWGT_FAULT_REPORT_DIR says (docs/reliability/)."""
    out = os.environ.get("SHADOWGT_FAULT_REPORT_DIR")
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / f"{report['test']}.json").write_text(json.dumps(report, indent=2) + "\n")


WORKER_START_S = 5
"""Time for a fresh worker process to import and register before it can clean up."""

MASK_JOB = make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T16:59:00", "step_s": 60},
                        output={"mask_method": "exact", "images": True})  # 120 frames, 5 chunks


def assert_every_frame_exactly_once(client, job):
    st = client.get(job["status_url"]).json()
    frames = client.get(f"{job['status_url']}/frames").json()
    assert [f["index"] for f in frames] == list(range(st["frames_total"]))
    assert all(f["status"] == "done" for f in frames)
    assert st["frames_done"] == st["frames_total"] and st["frames_failed"] == 0
    names = zipfile.ZipFile(io.BytesIO(client.get(f"{job['status_url']}/archive.zip").content)).namelist()
    assert len(names) == len(set(names))
    assert sorted(n for n in names if n.startswith("masks/")) == [f"masks/{i:06d}.png" for i in range(st["frames_total"])]


def mask_of(client, frame) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(client.get(frame["mask_url"]).content))) > 127


@pytest.mark.timeout(600)  # its own bounds: 120 s, then the abandoned-chunk bound + 120 s, then the job
def test_worker_killed_mid_chunk_the_job_still_finishes(stack, redis_server):
    client, worker, data, tmp = stack
    conn = redis_server.client()
    job = client.post("/v1/jobs", json=MASK_JOB).json()
    # One POV-Ray process at a time, two frames each, a sun a frame: a chunk's frames end two by two,
    # so the kill lands inside a chunk (with 16 processes at once, or 16 suns a frame, a whole chunk
    # ends within a poll or two).
    victim = worker(SHADOWGT_RENDER_PROCESSES="1", SHADOWGT_FRAMES_PER_PROCESS="2", SHADOWGT_MASK_SUNS_PER_FRAME="1")
    wait_for(lambda: client.get(job["status_url"]).json()["frames_done"] >= 3, 120, interval_s=0.05,
             what="the first frames")
    (rq_worker,) = Worker.all(connection=conn)
    chunk_id = rq_worker.get_current_job_id()
    assert chunk_id and chunk_id.startswith(job["id"] + "-"), chunk_id
    first = int(chunk_id.rsplit("-", 1)[1])
    killed = kill_worker_tree(victim)
    killed_at = time.monotonic()
    killed_utc = datetime.now(timezone.utc)
    # The horse is a fork of the worker: a python process below it.
    assert any("python" in name.lower() for pid, name in killed[1:]), f"no work horse among the killed: {killed}"
    st = client.get(job["status_url"]).json()
    done_at_kill = st["frames_done"]
    frames = client.get(f"{job['status_url']}/frames").json()
    chunk_done = sum(1 for f in frames if first <= f["index"] < first + chunk_frames_for(120) and f["status"] == "done")
    assert chunk_done < chunk_frames_for(120), "the chunk ended before the kill: nothing was interrupted"
    # Nothing of the killed work goes on: no orphan horse finishes the chunk behind our back.
    time.sleep(3)
    assert client.get(job["status_url"]).json()["frames_done"] == done_at_kill
    assert Job.fetch(chunk_id, connection=conn).retries_left == CHUNK_RETRIES
    worker()
    # The abandoned chunk is retried (RQ counts a retry) within ABANDONED_CHUNK_BOUND_S of the
    # kill, however busy the new worker is with the job's other chunks: it cleans while busy too.
    wait_for(lambda: Job.fetch(chunk_id, connection=conn).retries_left < CHUNK_RETRIES,
             ABANDONED_CHUNK_BOUND_S + 120, interval_s=0.1, what="the killed chunk to be retried")
    retried_s = time.monotonic() - killed_at
    st = wait_for(lambda: (lambda s: s if s["status"] in ("finished", "failed") else None)(
        client.get(job["status_url"]).json()), 240, what="the job to finish after the kill")
    finished_s = time.monotonic() - killed_at
    assert st["status"] == "finished", st
    # The last chunk finishes the job from inside its RQ execution: wait for RQ to close it too.
    chunks = wait_for(lambda: (lambda cs: cs if all(c.ended_at for c in cs) else None)(
        [Job.fetch(f"{job['id']}-{a:06d}", connection=conn) for a in range(0, 120, chunk_frames_for(120))]),
        30, what="RQ to record every chunk's end")
    busy_s = max((c.ended_at - c.started_at).total_seconds() for c in chunks if c.id != chunk_id)
    # The bound holds busy or idle (the worker cleans from its horse-watching loop and its dequeue
    # times out every POLL_S); the new worker's start-up is the only slack.
    bound_s = ABANDONED_CHUNK_BOUND_S + WORKER_START_S
    report = {
        "test": "test_worker_killed_mid_chunk_the_job_still_finishes",
        "frames_total": 120, "frames_done_at_kill": done_at_kill, "killed_chunk_first_frame": first,
        "killed_processes": [name for _, name in killed],
        "kill_to_retry_s": round(retried_s, 2), "retry_bound_s": round(bound_s, 2),
        "abandoned_chunk_bound_s": ABANDONED_CHUNK_BOUND_S,
        "longest_other_chunk_s": round(busy_s, 2), "worker_start_s": WORKER_START_S,
        "kill_to_finished_s": round(finished_s, 2),
        "chunks": [{"id": c.id, "retries_left": c.retries_left,
                    "started_after_kill_s": round((c.started_at.replace(tzinfo=timezone.utc) - killed_utc).total_seconds(), 2),
                    "ended_after_kill_s": round((c.ended_at.replace(tzinfo=timezone.utc) - killed_utc).total_seconds(), 2)}
                   for c in chunks],
    }
    cam, objects = MASK_JOB["camera"], MASK_JOB["scene"]["objects"]
    wrong_px = []
    for f in client.get(f"{job['status_url']}/frames").json():
        ref, sil = reference_masks(cam, objects, f["sun_azimuth_deg"], f["sun_apparent_elevation_deg"])
        mask = mask_of(client, f)
        assert_exact_mask(mask, ref, sil, f"frame {f['index']}")
        wrong_px.append(int((mask != ref).sum()))
    report["wrong_pixels_against_analytic_all_frames"] = sum(wrong_px)
    write_fault_report(report)
    print("\n" + json.dumps(report))
    assert retried_s <= bound_s
    # Only the killed chunk was retried, once.
    assert [c.retries_left for c in chunks] == [CHUNK_RETRIES - (c.id == chunk_id) for c in chunks]
    assert_every_frame_exactly_once(client, job)


def _wrapper(tmp, name, body):
    path = tmp / name
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(0o755)
    return path


def test_povray_that_writes_garbage_or_crashes_is_retried_then_the_frame_fails(stack):
    """Frames whose sun sits in one band always get garbage; the others render: the rest goes on."""
    client, worker, data, tmp = stack
    # A POV-Ray that crashes on its first call, writes garbage for scenes containing the marker
    # azimuth of frame 2, and otherwise runs the real POV-Ray.
    counter = tmp / "calls"
    job_req = make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:05:00", "step_s": 60})

    from shadowgt.request import JobRequest
    from shadowgt.plan import plan_frames
    from shadowgt.scene import prepare_scene

    plan = plan_frames(JobRequest.model_validate(job_req))
    scene = prepare_scene(JobRequest.model_validate(job_req))
    marker = repr(float(scene.transform.direction(plan.sun_direction_enu[2])[0]))
    fake = _wrapper(tmp, "povray-flaky", f"""
touch {counter}.$$
if mkdir {counter}.first 2>/dev/null; then kill -SEGV $$; fi
if grep -q -- '{marker}' scene.pov; then printf 'P6\\n8 8\\n65535\\ngarbage' > frame0.ppm; exit 0; fi
exec /usr/bin/povray "$@"
""")
    job = client.post("/v1/jobs", json=job_req).json()
    # One POV-Ray process at a time, so the calls can be counted: one batch of six frames. The stand-in
    # counts its calls in files outside its folder: the sandbox would stop that.
    worker(SHADOWGT_POVRAY=str(fake), SHADOWGT_RENDER_PROCESSES="1", SHADOWGT_SANDBOX="off")
    st = wait_for(lambda: (lambda s: s if s["status"] in ("finished", "failed") else None)(
        client.get(job["status_url"]).json()), 240, what="the job to end")
    frames = client.get(f"{job['status_url']}/frames").json()
    assert st["status"] == "finished", st
    assert [f["status"] for f in frames] == ["done", "done", "failed", "done", "done", "done"]
    # The garbage frame says 8 x 8 at 16 bits (384 bytes) and holds 7.
    assert frames[2]["error"] == f"frame0.ppm: PPM holds 7 bytes of pixels, needs {8 * 8 * 3 * 2}", frames[2]["error"]
    assert st["frames_done"] == 5 and st["frames_failed"] == 1
    assert frames[2]["mask_url"] is None
    assert client.get(f"{job['status_url']}/frames/2/mask.png").status_code == 404
    # The batch crashed (1 call) and was retried frame by frame: five good frames (5 calls)
    # and the garbage one, tried FRAME_ATTEMPTS times; nothing more.
    assert len(list(tmp.glob("calls.[0-9]*"))) == 1 + 5 + FRAME_ATTEMPTS


def test_unwritable_data_directory_fails_the_job_with_the_reason(stack):
    client, worker, data, tmp = stack
    job = client.post("/v1/jobs", json=make_request(time={"start": "2012-06-23T15:00:00",
                                                          "end": "2012-06-23T15:02:00", "step_s": 60})).json()
    # The masks folder cannot be created: a file stands in its way (root ignores chmod).
    (data / "jobs" / job["id"] / "masks").write_text("not a folder")
    worker()
    st = wait_for(lambda: (lambda s: s if s["status"] in ("finished", "failed") else None)(
        client.get(job["status_url"]).json()), 120, what="the job to end")
    assert st["status"] == "failed" and st["error"].startswith("storage:"), st
    assert st["frames_done"] == 0
    names = zipfile.ZipFile(io.BytesIO(client.get(f"{job['status_url']}/archive.zip").content)).namelist()
    assert not [n for n in names if n.endswith(".png")]
    assert not list((data / "jobs" / job["id"]).rglob(".tmp-*"))


@pytest.mark.timeout(600)  # its own bounds: 120 s of progress, then the job
def test_api_restart_loses_nothing(redis_server, tmp_path):
    import httpx

    from tests.stack import free_port, stack_env, start_api, start_worker

    redis_server.client().flushall()
    data = tmp_path / "data"
    env = stack_env(redis_server.url, data)
    port = free_port()
    api = start_api(env, port, log=tmp_path / "api.log")
    base = f"http://127.0.0.1:{port}"
    w = start_worker(env, log=tmp_path / "worker.log")
    try:
        job = httpx.post(f"{base}/v1/jobs", json=MASK_JOB, timeout=30).json()
        wait_for(lambda: httpx.get(base + job["status_url"]).json()["frames_done"] > 0, 120, interval_s=0.05,
                 what="progress")
        stop_process(api)
        # The job is mid-run while no API runs (Redis says so; the API is down).
        mid = redis_server.client().hmget(f"shadowgt:job:{job['id']}", "status", "frames_done")
        assert mid[0] == b"running" and 0 < int(mid[1]) < 120, mid
        api = start_api(env, port, log=tmp_path / "api.log")
        with httpx.Client(base_url=base, timeout=30) as client:
            st = wait_for(lambda: (lambda s: s if s["status"] in ("finished", "failed") else None)(
                client.get(job["status_url"]).json()), 240, what="the job to finish")
            assert st["status"] == "finished" and st["frames_failed"] == 0, st
            assert_every_frame_exactly_once(client, job)
    finally:
        stop_process(api)
        stop_process(w)


@pytest.mark.timeout(600)  # its own bounds: 120 + 300 s
def test_redis_restart_loses_no_accepted_job(tmp_path):
    import httpx

    from tests.stack import RedisServer, free_port, stack_env, start_api, start_worker

    server = RedisServer(tmp_path / "redis", appendonly=True)
    data = tmp_path / "data"
    env = stack_env(server.url, data)
    port = free_port()
    api = start_api(env, port, log=tmp_path / "api.log")
    base = f"http://127.0.0.1:{port}"
    w = start_worker(env, log=tmp_path / "worker.log")
    try:
        job = httpx.post(f"{base}/v1/jobs", json=MASK_JOB, timeout=30).json()
        wait_for(lambda: httpx.get(base + job["status_url"]).json()["frames_done"] > 0, 120, what="progress")
        server.stop()
        r = httpx.get(base + job["status_url"], timeout=30)
        assert r.status_code == 503 and "Redis" in r.json()["detail"]
        assert httpx.post(f"{base}/v1/jobs", json=MASK_JOB, timeout=30).status_code == 503
        time.sleep(2)
        server.start()
        st = wait_for(lambda: (lambda s: s if s.get("status") == "finished" else None)(
            httpx.get(base + job["status_url"], timeout=30).json()), 300, interval_s=1, what="the job to finish")
        assert st["frames_done"] == 120 and st["frames_failed"] == 0
        frames = httpx.get(base + job["status_url"] + "/frames", timeout=30).json()
        assert [f["index"] for f in frames] == list(range(120)) and all(f["status"] == "done" for f in frames)
    finally:
        stop_process(api)
        stop_process(w)
        server.stop()
