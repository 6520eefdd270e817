"""Job state that scales (issue 14 items 5 and 10, issue 15 item 4), against a real redis-server:
per-key indexes and an exact active set, packed frame results, chunks fed lazily, the frame
table paged and streamed, cancel without scanning the queue, a million-frame job."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from shadowgt.request import JobRequest
from shadowgt.plan import plan_frames
from shadowgt.queue import (
    RECORD,
    ActiveJobLimit,
    JobQueue,
    JobStatus,
    errors_key,
    job_key,
    new_job_id,
    results_key,
)
from shadowgt.settings import Settings
from tests.conftest import make_request
from tests.stack import wait_for

# No frame: a daily window that the time range never enters (planned without the sun).
ZERO_FRAME_JOB = make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:10:00", "step_s": 60,
                                    "daily_window": ["03:00", "04:00"]})
# Tiny, mask only, sun up: quick to render for real.
TINY = {"position_m": [2.0, -3.0, 1.6], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 50, "width_px": 32, "height_px": 24}
# 999,370 frames: a year (2013) every 30 s within a daily window of 00:00-22:49.
MILLION_JOB = make_request(time={"start": "2013-01-01T00:00:00", "end": "2013-12-31T23:59:30", "step_s": 30,
                                 "daily_window": ["00:00", "22:49"]}, camera=TINY)
MILLION_FRAMES = 365 * (22 * 120 + 49 * 2)


def app_client(redis_server, tmp_path, **settings) -> TestClient:
    from service.app import create_app

    redis_server.client().flushall()
    s = Settings(REDIS_URL=redis_server.url, SHADOWGT_DATA_DIR=tmp_path / "data", **settings)
    return TestClient(create_app(s))


def queued_chunks(q: JobQueue, job_id: str) -> int:
    """The job's chunks waiting on the render queue (not the sweep that may wait beside them)."""
    return sum(1 for i in q.render_queue.get_job_ids() if i.startswith(job_id + "-"))


# --- item 5: per-key indexes --------------------------------------------------------------

def test_another_keys_many_jobs_neither_bypass_the_limit_nor_hide_a_keys_jobs(redis_server, tmp_path):
    c = app_client(redis_server, tmp_path, SHADOWGT_API_KEYS="k1,k2", SHADOWGT_MAX_ACTIVE_JOBS_PER_KEY=2)
    k1, k2 = {"X-API-Key": "k1"}, {"X-API-Key": "k2"}
    mine = [c.post("/v1/jobs", json=make_request(), headers=k1).json()["id"] for _ in range(2)]
    for _ in range(2000):
        r = c.post("/v1/jobs", json=ZERO_FRAME_JOB, headers=k2)
        assert r.status_code == 202, r.text
    # k2's 2,000 jobs all finished at once (no frames), so none of them counts as active.
    assert c.get(f"/v1/jobs/{r.json()['id']}", headers=k2).json()["status"] == "finished"
    for _ in range(2):
        r = c.post("/v1/jobs", json=make_request(), headers=k1)
        assert r.status_code == 422 and "max_active_jobs_per_key" in r.json()["detail"][0]["msg"], r.text
    listed = c.get("/v1/jobs", headers=k1).json()
    assert sorted(j["id"] for j in listed) == sorted(mine)
    assert len(c.get("/v1/jobs?limit=500", headers=k2).json()) == 500
    # Cancelling one of k1's jobs frees exactly one place.
    assert c.delete(f"/v1/jobs/{mine[0]}", headers=k1).status_code == 200
    assert c.post("/v1/jobs", json=make_request(), headers=k1).status_code == 202
    assert c.post("/v1/jobs", json=make_request(), headers=k1).status_code == 422


def test_concurrent_creates_never_pass_the_active_limit(redis_server):
    redis_server.client().flushall()
    q = JobQueue(redis_server.client())
    accepted, refused = [], []

    def post():
        job_id = new_job_id()
        try:
            q.create(job_id, make_request(), 10, owner="a" * 32, max_active=3)
            accepted.append(job_id)
        except ActiveJobLimit:
            refused.append(job_id)

    threads = [threading.Thread(target=post) for _ in range(16)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(accepted) == 3 and len(refused) == 13
    assert q.active_jobs("a" * 32) == 3


def test_the_active_set_follows_every_status_change_exactly_once(redis_server):
    redis_server.client().flushall()
    q = JobQueue(redis_server.client())
    owner = "b" * 32
    ids = [new_job_id() for _ in range(4)]
    for i in ids:
        q.create(i, make_request(), 48, owner=owner)
    assert q.active_jobs(owner) == 4
    q.set_status(ids[0], JobStatus.running)
    assert q.active_jobs(owner) == 4
    for end in (JobStatus.finished, JobStatus.failed, JobStatus.canceled):
        q.set_status(ids[1], end)  # only the first end counts
    q.set_status(ids[2], JobStatus.canceled)
    assert q.active_jobs(owner) == 2
    assert q.active_jobs("") == 0  # another owner's set is another set
    assert [s.id for s in q.recent(10, owner=owner)] == ids[::-1]
    assert q.recent(10, owner="") == []


# --- packed frame results -------------------------------------------------------------------

def test_frame_results_count_each_frame_once_and_track_bytes(redis_server):
    redis_server.client().flushall()
    r = redis_server.client()
    q = JobQueue(r)
    owner = "c" * 32
    job_id = new_job_id()
    q.create(job_id, make_request(), 1_000_000, owner=owner)
    q.record_frame(job_id, 5, "done", 17, nbytes=100)
    q.record_frame(job_id, 5, "done", 17, nbytes=120)  # a retried chunk rewrote it
    q.record_frame(job_id, 6, "failed", 0, "POV-Ray said no", nbytes=0)
    q.record_frame(job_id, 7, "done", 3, reused_from=2, nbytes=50)
    q.record_frame(job_id, 6, "done", 9, nbytes=30)  # failed once, then done
    q.record_frame(job_id, 8, "done", 4, nbytes=10)
    q.record_frame(job_id, 8, "failed", 0, "then it failed", nbytes=0)
    st = q.summary(job_id)
    assert (st.frames_done, st.frames_failed, st.bytes_written) == (3, 1, 200)
    assert q.bytes_used(owner) == 200
    assert q.frame_results(job_id, 0, 10) == {5: ("done", 17, "", None), 6: ("done", 9, "", None),
                                              7: ("done", 3, "", 2), 8: ("failed", 0, "then it failed", None)}
    assert r.hlen(errors_key(job_id)) == 1
    q.record_frame(job_id, 999_999, "failed", 0, "the last frame failed")
    assert q.frame_results(job_id, 999_990, 1_000_000) == {999_999: ("failed", 0, "the last frame failed", None)}
    # A million frames' results: 13 bytes each, in one string.
    assert r.strlen(results_key(job_id)) == 1_000_000 * RECORD.size
    assert r.memory_usage(results_key(job_id)) < 20 * 1024**2
    # A purged job records nothing more, and its keys do not come back.
    q.purge_state(job_id)
    assert q.bytes_used(owner) == 0
    assert q.record_frame(job_id, 1, "done", 1, nbytes=10) is False
    assert not r.exists(job_key(job_id), results_key(job_id))


# --- skip_night without the sun of every frame -----------------------------------------------

@pytest.mark.parametrize("lat, lon, tz, start, end, step_s", [
    (20.57, -100.37, "America/Mexico_City", "2013-01-01T00:00:00", "2013-03-01T00:00:00", 30),
    (69.65, 18.96, "Europe/Oslo", "2013-01-01T00:00:00", "2013-12-31T23:50:00", 300),  # polar night and day
    (-77.85, 166.67, "Antarctica/McMurdo", "2013-02-01T00:00:00", "2013-04-01T00:00:00", 120),
    (0.0, 0.0, "UTC", "2013-03-18T00:00:00", "2013-03-25T00:00:00", 7),
])
def test_night_frames_are_dropped_exactly_as_the_full_plan_does(lat, lon, tz, start, end, step_s):
    from shadowgt.timeline import planned_instants

    req = JobRequest.model_validate(make_request(
        location={"latitude_deg": lat, "longitude_deg": lon, "timezone": tz},
        time={"start": start, "end": end, "step_s": step_s, "skip_night": True}))
    fast = planned_instants(req)
    # The reference: every frame's own SPA sun, as planning does.
    full = plan_frames(req).times_utc
    assert len(full) > 1000 and fast.equals(full)


# --- item 10: the frame table paged and streamed --------------------------------------------

def test_frame_pages_are_slices_of_the_streamed_table(redis_server, tmp_path):
    c = app_client(redis_server, tmp_path)
    req = make_request(time={"start": "2012-06-23T06:00:00", "end": "2012-06-24T06:00:00", "step_s": 600,
                             "skip_night": True})
    job = c.post("/v1/jobs", json=req).json()
    url = f"{job['status_url']}/frames"
    whole = c.get(url)
    assert whole.status_code == 200 and whole.headers["content-type"].startswith("application/json")
    rows = whole.json()
    # The reference: the whole plan, by the planner's own rows.
    plan = plan_frames(JobRequest.model_validate(req))
    assert int(whole.headers["x-total-count"]) == len(rows) == len(plan) > 50
    for i, row in enumerate(rows):
        assert {k: row[k] for k in plan.row(i)} == plan.row(i)
        assert row["status"] == "pending" and row["mask_url"] is None
    page = c.get(url, params={"offset": 10, "limit": 25})
    assert page.status_code == 200 and page.json() == rows[10:35]
    assert page.headers["x-total-count"] == str(len(rows))
    assert c.get(url, params={"offset": len(rows) - 3, "limit": 25}).json() == rows[-3:]
    assert c.get(url, params={"offset": len(rows) + 5, "limit": 25}).json() == []
    assert c.get(url, params={"offset": 7}).json() == rows[7:]
    for bad, field in [({"limit": 10_001}, "limit"), ({"limit": 0}, "limit"), ({"offset": -1}, "offset"),
                       ({"limit": "1e3"}, "limit")]:
        r = c.get(url, params=bad)
        assert r.status_code == 422 and ["query", field] in [e["loc"] for e in r.json()["detail"]], (bad, r.text)


@pytest.mark.timeout(600)  # its own bound: 240 s for 120 frames
def test_lazy_feeding_renders_every_frame_once_with_a_bounded_queue(stack, monkeypatch):
    client, worker, data, tmp = stack
    # The stack's app feeds 32 chunks ahead; this job has 5 chunks of 24: see it fed 1 at a time.
    client.app.state.queue.chunks_ahead = 1
    req = make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T16:59:00", "step_s": 60},
                       camera=TINY)
    job = client.post("/v1/jobs", json=req).json()
    q = client.app.state.queue
    assert q.fed_chunks(job["id"]) == 1
    assert queued_chunks(q, job["id"]) == 1
    lengths = []
    worker(SHADOWGT_CHUNKS_AHEAD="1")

    def ended():
        lengths.append(queued_chunks(q, job["id"]))
        s = client.get(job["status_url"]).json()
        return s if s["status"] in ("finished", "failed") else None

    st = wait_for(ended, 240, interval_s=0.05, what="the job to finish")
    assert st["status"] == "finished" and st["frames_done"] == 120 and st["frames_failed"] == 0
    assert max(lengths) <= 1 and q.fed_chunks(job["id"]) == 5
    frames = client.get(f"{job['status_url']}/frames").json()
    assert [f["status"] for f in frames] == ["done"] * 120
    # Each frame was recorded once: the byte total is exactly the files on disk.
    on_disk = sum(p.stat().st_size for p in (data / "jobs" / job["id"] / "masks").iterdir())
    assert q.summary(job["id"]).bytes_written == on_disk == q.bytes_used("")
    assert (data / "jobs" / job["id"] / "frames.csv").read_text().count("\n") == 121


def test_a_million_frame_job_is_cheap_to_post_page_and_cancel(redis_server, tmp_path):
    c = app_client(redis_server, tmp_path)
    r = redis_server.client()
    t0 = time.perf_counter()
    resp = c.post("/v1/jobs", json=MILLION_JOB)
    post_s = time.perf_counter() - t0
    assert resp.status_code == 202, resp.text
    job = resp.json()
    # Generous bounds for a shared test machine; bench/growth.py measures the real figures.
    assert post_s < 10, post_s
    q = JobQueue(r)
    assert queued_chunks(q, job["id"]) == 32
    st = c.get(job["status_url"]).json()
    assert st["frames_total"] == MILLION_FRAMES and st["status"] == "queued"
    page = c.get(f"{job['status_url']}/frames", params={"offset": MILLION_FRAMES - 100, "limit": 100})
    assert page.headers["x-total-count"] == str(MILLION_FRAMES)
    last = page.json()[-1]
    assert last["index"] == MILLION_FRAMES - 1 and last["time_local"] == "2013-12-31T22:48:30-06:00"
    t0 = time.perf_counter()
    assert c.delete(job["status_url"]).json()["status"] == "canceled"
    assert time.perf_counter() - t0 < 5
    # The queue holds the 32 chunks fed before the cancel; nothing more is ever fed.
    assert q.feed(job["id"], 5) == 0 and q.fed_chunks(job["id"]) == 32
    used = sum(r.memory_usage(k) or 0 for k in r.scan_iter(f"shadowgt:job:{job['id']}*"))
    assert used < 1024**2, used


def test_cancel_skips_fed_chunks_and_feeds_no_more(stack):
    client, worker, data, tmp = stack
    req = make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-30T15:00:00", "step_s": 30,
                             "daily_window": ["10:00", "17:00"]}, camera=TINY)
    job = client.post("/v1/jobs", json=req).json()
    q = client.app.state.queue
    assert client.delete(job["status_url"]).json()["status"] == "canceled"
    worker()
    wait_for(lambda: q.render_queue.count == 0 and not q.render_queue.started_job_registry.get_job_ids(), 60,
             what="the canceled job's chunks to be skipped")
    time.sleep(1)
    st = client.get(job["status_url"]).json()
    assert st["status"] == "canceled" and st["frames_done"] == 0
    assert q.fed_chunks(job["id"]) == 32 and queued_chunks(q, job["id"]) == 0


def test_the_whole_table_is_streamed_with_flat_memory(redis_server, tmp_path):
    import asyncio
    import tracemalloc

    from service.routes.jobs import list_frames

    c = app_client(redis_server, tmp_path)
    n = 100_000
    req = make_request(time={"start": "2013-01-01T00:00:00", "end": "2013-02-04T17:19:30", "step_s": 30}, camera=TINY)
    job = c.post("/v1/jobs", json=req).json()
    q, data = c.app.state.queue, c.app.state.data_dir
    assert q.summary(job["id"]).frames_total == n

    async def consume(resp) -> tuple[int, bytes, bytes]:
        size, head, tail = 0, b"", b""
        async for block in resp.body_iterator:
            size += len(block)
            head = (head + block)[:200]
            tail = (tail + block)[-600:]
        return size, head, tail

    tracemalloc.start()
    try:
        resp = list_frames(job["id"], q, data, "", offset=0, limit=None)
        size, head, tail = asyncio.run(consume(resp))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert resp.headers["x-total-count"] == str(n)
    assert head.startswith(b'[{"index":0,') and tail.endswith(b"}]")
    assert f'"index":{n - 1},'.encode() in tail
    # The body is about 38 MB (and its rows as dicts several times that); the server holds a block of 5,000 frames.
    assert size > 30 * 1024**2 and peak < 20 * 1024**2, (size, peak)
