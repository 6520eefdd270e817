"""Previews cannot starve jobs (issue 14, item 8): previews are bounded per key (429 naming
``max_active_previews_per_key``), and a worker takes its queues in turn, so a job's chunks keep
moving while previews wait. Nor can calibrations and evaluations (issue 26, item 7): with two or
more workers one takes renders and previews only (``shadowgt.stack.worker_queues``, what
``shadowgt up`` starts). Real redis-server, API app, worker processes, POV-Ray."""

from __future__ import annotations

import io
import time
import zipfile

import numpy as np
import redis
from fastapi.testclient import TestClient
from PIL import Image

from service.app import create_app
from shadowgt.preview import preview_key
from shadowgt.settings import Settings
from shadowgt.stack import worker_queues
from tests.conftest import make_request
from tests.stack import stack_env, start_worker, stop_process, wait_for

KEYS = [f"key-{k:02d}" for k in range(10)]
PREVIEW = {"request": make_request(output={"mask_method": "exact", "images": True}), "frame_index": 0}
# About 1.5 s of rendering on one worker: 3 frames, images on.
JOB = make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:02:00", "step_s": 60},
                   camera={"width_px": 96, "height_px": 72})


def keyed_client(stack) -> TestClient:
    client, worker, data, tmp = stack
    s = client.app.state.settings
    return TestClient(create_app(Settings(REDIS_URL=s.redis_url, SHADOWGT_DATA_DIR=data,
                                          SHADOWGT_API_KEYS=",".join(KEYS))))


def post_preview(client, key):
    return client.post("/v1/previews", json=PREVIEW, headers={"X-API-Key": key})


def test_previews_are_bounded_per_key(stack):
    client, worker, data, tmp = stack
    c = keyed_client(stack)
    limit = c.app.state.settings.max_active_previews_per_key
    assert limit == 4
    urls = [post_preview(c, KEYS[0]) for _ in range(limit)]
    assert all(r.status_code == 202 for r in urls), [r.text for r in urls]
    r = post_preview(c, KEYS[0])
    assert r.status_code == 429, r.text
    d = r.json()["detail"][0]
    assert d["loc"] == ["settings", "max_active_previews_per_key"] and "at most 4" in d["msg"]
    assert post_preview(c, KEYS[1]).status_code == 202  # another key has its own bound
    worker()
    for r in urls:
        u = r.json()["status_url"]
        wait_for(lambda: c.get(u, headers={"X-API-Key": KEYS[0]}).json()["status"] == "finished", 120,
                 what="the previews")
    assert post_preview(c, KEYS[0]).status_code == 202  # they ended: the key may preview again


def test_a_job_does_not_wait_behind_forty_previews(stack):
    client, worker, data, tmp = stack
    c = keyed_client(stack)
    worker()
    wait_for(lambda: client.get("/healthz").json()["workers_by_sandbox"]["bwrap"] == 1, 60, what="the worker")
    previews = []
    for key in KEYS:
        for _ in range(4):
            r = post_preview(c, key)
            assert r.status_code == 202, r.text
            previews.append((key, r.json()["status_url"]))
    t0 = time.monotonic()  # the previews are queued (the first may be running)
    job = c.post("/v1/jobs", json=JOB, headers={"X-API-Key": KEYS[0]}).json()
    wait_for(lambda: c.get(job["status_url"], headers={"X-API-Key": KEYS[0]}).json()["status"] == "finished", 300,
             interval_s=0.1, what="the job")
    wait_s = time.monotonic() - t0
    job_finished_at = c.get(job["status_url"], headers={"X-API-Key": KEYS[0]}).json()["finished_at"]
    # By the worker's own clock (both are utc_now_iso, to the millisecond): previews that ended
    # while this test polled under load are not counted as ahead of the job.
    conn = redis.Redis.from_url(c.app.state.settings.redis_url, decode_responses=True)
    states = [conn.hgetall(preview_key(u.rsplit("/", 1)[-1])) for k, u in previews]
    assert all(st.get("finished_at") for st in states if st.get("status") == "finished"), states
    done = sum(1 for st in states if st.get("finished_at") and st["finished_at"] <= job_finished_at)
    print(f"job finished {wait_s:.1f} s after it was posted, behind {done} of {len(previews)} previews")
    # Taken in turn: the job's one chunk comes after at most a couple of previews, not all 40.
    assert done <= 5, done
    # And the job itself is not slow: a few seconds for its frames, not the 40 previews' minute.
    assert wait_s < 30, wait_s
    wait_for(lambda: all(c.get(u, headers={"X-API-Key": k}).json()["status"] == "finished" for k, u in previews),
             300, interval_s=1, what="the previews")


def blank_png(width: int, height: int) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.full((height, width), 255, np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


CALIBRATION_IMAGES = 40
"""Blank 4096 × 3072 images a calibration, the most it may have: a second or two each (no chessboard to
find), so each calibration holds a worker for about a minute."""
JOB_BOUND_S = 15
"""B's 3-frame job renders in 1.6 s with a worker free for it; behind a calibration it waits ~a minute."""


def test_a_job_does_not_wait_behind_calibrations_and_evaluations_of_another_key(stack, redis_server):
    client, worker, data, tmp = stack
    c = keyed_client(stack)
    a, b = {"X-API-Key": KEYS[0]}, {"X-API-Key": KEYS[1]}
    procs = [start_worker(stack_env(redis_server.url, data), log=tmp / "workers.log", queues=q)
             for q in worker_queues(2)]
    try:
        wait_for(lambda: client.get("/healthz").json()["workers_by_sandbox"]["bwrap"] == 2, 60, what="the workers")
        # Key A: a small job to evaluate, then as many calibrations and evaluations as it may have.
        mine = c.post("/v1/jobs", json=JOB, headers=a).json()
        wait_for(lambda: c.get(mine["status_url"], headers=a).json()["status"] == "finished", 120, what="A's job")
        blank = blank_png(4096, 3072)
        form = {"pattern_cols": "9", "pattern_rows": "6", "square_size_m": "0.1"}
        tasks = []
        for _ in range(2):
            r = c.post("/v1/calibrations", data=form, headers=a,
                       files=[("files", (f"b{k}.png", blank, "image/png")) for k in range(CALIBRATION_IMAGES)])
            assert r.status_code == 202, r.text
            tasks.append(r.json()["status_url"])
        masks = {f"{i:06d}.png": c.get(f"{mine['status_url']}/frames/{i}/mask.png", headers=a).content for i in range(3)}
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as zf:
            for name, png in masks.items():
                zf.writestr(name, png)
        for _ in range(2):
            r = c.post(f"/v1/jobs/{mine['id']}/evaluate", headers=a,
                       files={"predictions": ("pred.zip", buf.getvalue(), "application/zip")})
            assert r.status_code == 202, r.text
            tasks.append(r.json()["status_url"])
        wait_for(lambda: c.get(tasks[0], headers=a).json()["status"] == "running", 60, what="a calibration to run")
        # Key B: a 3-frame job, posted while A's tasks hold (or wait for) the analysis queue.
        t0 = time.monotonic()
        job = c.post("/v1/jobs", json=JOB, headers=b).json()
        wait_for(lambda: c.get(job["status_url"], headers=b).json()["status"] == "finished", 300, interval_s=0.1,
                 what="B's job")
        wait_s = time.monotonic() - t0
        states = [c.get(u, headers=a).json()["status"] for u in tasks]
        print(f"\nB's 3-frame job finished {wait_s:.1f} s after it was posted; A's tasks then: {states}")
        assert wait_s < JOB_BOUND_S, (wait_s, states)
        # A's calibrations were in the way all along: one running, the other waiting for the same worker.
        assert set(states[:2]) <= {"queued", "running"}, states
    finally:
        for p in procs:
            stop_process(p)
