"""Issue 14, round 2, item 6: one big request must not freeze the API.

Validation runs in the threadpool with shapely's O(n log n) simplicity check; the validated
request is stored once, and listing jobs, the frame table and frame files never parse it again.
"""

from __future__ import annotations

import json
import math
import threading
import time

import httpx
import pytest
from fastapi.testclient import TestClient

from shadowgt.request import JobRequest
from shadowgt.settings import Settings
from tests.conftest import make_request
from tests.stack import free_port, stack_env, start_api, stop_process


def prisms(n: int, vertices: int = 256) -> dict:
    req = make_request()
    req["scene"]["objects"] = [
        {"type": "prism", "height_m": 5.0, "footprint_m": [
            [round(10.0 * (k % 50) + 3 * math.cos(2 * math.pi * i / vertices), 2),
             round(10.0 * (k // 50) + 20 + 3 * math.sin(2 * math.pi * i / vertices), 2)] for i in range(vertices)]}
        for k in range(n)]
    req["time"]["end"] = req["time"]["start"]
    return req


def test_prism_simplicity_is_not_quadratic():
    """100 prisms × 256 vertices: the pairwise edge check took about 1 s each (a minute for the
    issue's 2,000); GEOS takes about a millisecond."""
    req = prisms(100)
    t = time.monotonic()
    JobRequest.model_validate(req)
    assert time.monotonic() - t < 5.0


def test_listing_and_frames_never_parse_the_stored_request(redis_server, tmp_path):
    """Spoil the stored request: the listing, the frame table and frame files still answer,
    so none of them parsed it (they did, 1 s a listing for a 9.4 MB request)."""
    from service.app import create_app

    r = redis_server.client()
    r.flushall()
    c = TestClient(create_app(Settings(REDIS_URL=redis_server.url, SHADOWGT_DATA_DIR=tmp_path / "data")),
                   raise_server_exceptions=False)
    job = c.post("/v1/jobs", json=make_request()).json()
    r.hset(f"shadowgt:job:{job['id']}", "request", "{not json")
    listed = c.get("/v1/jobs")
    assert listed.status_code == 200 and [j["id"] for j in listed.json()] == [job["id"]]
    frames = c.get(f"/v1/jobs/{job['id']}/frames")
    assert frames.status_code == 200 and len(frames.json()) == 11
    assert c.get(f"/v1/jobs/{job['id']}/frames/0/mask.png").status_code == 404  # not rendered, not a 500
    assert c.post("/v1/jobs", json=make_request()).status_code == 202  # the active-job count reads no request


@pytest.mark.timeout(600)  # its own bounds: 120 + 300 s
def test_a_big_request_leaves_healthz_answering(redis_server, tmp_path):
    """600 prisms × 256 vertices (2.4 MB) through a real uvicorn while /healthz is timed."""
    redis_server.client().flushall()
    port = free_port()
    proc = start_api(stack_env(redis_server.url, tmp_path / "data"), port, log=tmp_path / "api.log")
    body = json.dumps(prisms(600), separators=(",", ":")).encode()
    waits: list[float] = []
    stop = threading.Event()

    def poll():
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=120) as h:
            while not stop.is_set():
                t = time.monotonic()
                assert h.get("/healthz").status_code == 200
                waits.append(time.monotonic() - t)
                time.sleep(0.05)

    try:
        th = threading.Thread(target=poll)
        th.start()
        time.sleep(0.3)
        t = time.monotonic()
        r = httpx.post(f"http://127.0.0.1:{port}/v1/jobs", content=body, timeout=300,
                       headers={"content-type": "application/json"})
        post_s = time.monotonic() - t
        stop.set()
        th.join()
    finally:
        stop.set()
        stop_process(proc)
    assert r.status_code == 202, r.text[:300]
    # On the event loop /healthz waited as long as the POST (69 s of 75 s in the issue).
    assert max(waits) < 2.0 or max(waits) < 0.3 * post_s, (max(waits), post_s)
    assert len(waits) >= 3
