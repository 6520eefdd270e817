"""Faults against real processes: nothing accepted is lost, nothing counted twice."""

from __future__ import annotations

import io
import signal
import time
import zipfile

from tests.conftest import make_request
from tests.stack import stop_process, wait_for
from worker.worker import ABANDONED_CHUNK_BOUND_S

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


def test_worker_killed_mid_chunk_the_job_still_finishes(stack):
    client, worker, data, tmp = stack
    job = client.post("/v1/jobs", json=MASK_JOB).json()
    victim = worker()
    wait_for(lambda: client.get(job["status_url"]).json()["frames_done"] >= 3, 120, interval_s=0.05,
             what="the first frames")
    # SIGKILL the worker and its work horse and POV-Rays mid-chunk.
    stop_process(victim, sig=signal.SIGKILL)
    killed_at = time.monotonic()
    done_at_kill = client.get(job["status_url"]).json()["frames_done"]
    assert done_at_kill < 120
    worker()
    # Bound: the abandoned chunk is noticed within ABANDONED_CHUNK_BOUND_S, retried after
    # its retry interval, and the job's remaining frames take the rest.
    st = wait_for(lambda: (lambda s: s if s["status"] == "finished" else None)(client.get(job["status_url"]).json()),
                  ABANDONED_CHUNK_BOUND_S + 180, what="the job to finish after the kill")
    assert st["status"] == "finished"
    assert_every_frame_exactly_once(client, job)
    recovered_s = time.monotonic() - killed_at
    print(f"\nkill to finished: {recovered_s:.1f} s ({done_at_kill} of 120 frames done at the kill)")
    assert recovered_s < ABANDONED_CHUNK_BOUND_S + 180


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
    import json

    from shadowgt.models import JobRequest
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
    # The stand-in counts its calls in files outside its folder: the sandbox would stop that.
    worker(SHADOWGT_POVRAY=str(fake), SHADOWGT_SANDBOX="off")
    st = wait_for(lambda: (lambda s: s if s["status"] in ("finished", "failed") else None)(
        client.get(job["status_url"]).json()), 240, what="the job to end")
    frames = client.get(f"{job['status_url']}/frames").json()
    assert st["status"] == "finished", st
    assert [f["status"] for f in frames] == ["done", "done", "failed", "done", "done", "done"]
    assert "PPM" in frames[2]["error"] or "frames" in frames[2]["error"]
    assert st["frames_done"] == 5 and st["frames_failed"] == 1
    assert frames[2]["mask_url"] is None
    assert client.get(f"{job['status_url']}/frames/2/mask.png").status_code == 404
    assert len(list(tmp.glob("calls.[0-9]*"))) > 3  # crashed once, retried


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
        wait_for(lambda: httpx.get(base + job["status_url"]).json()["frames_done"] > 0, 120, what="progress")
        stop_process(api)
        api = start_api(env, port, log=tmp_path / "api.log")
        before = httpx.get(base + job["status_url"]).json()["frames_done"]
        st = wait_for(lambda: (lambda s: s if s["status"] == "finished" else None)(
            httpx.get(base + job["status_url"]).json()), 240, what="the job to finish")
        assert st["frames_done"] == 120 >= before
    finally:
        stop_process(api)
        stop_process(w)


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
