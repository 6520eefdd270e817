"""Bounded disk and Redis (issue 14 item 9): the per-key byte quota, purge, retention and the
nearly-full data directory, with a real redis-server, real workers and real POV-Ray."""

from __future__ import annotations

import time

from fastapi.testclient import TestClient

from shadowgt.queue import JobQueue, job_key
from shadowgt.settings import Settings
from tests.conftest import make_request
from tests.stack import stack_env, start_worker, stop_process, wait_for

TINY = {"position_m": [2.0, -3.0, 1.6], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 50, "width_px": 32, "height_px": 24}
SMALL_JOB = make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:09:00", "step_s": 60},
                         camera=TINY)
"""Ten frames, mask only."""
TWO_CHUNKS = make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:47:00", "step_s": 60},
                          camera=TINY)
"""48 frames: two chunks of 24."""


def client_for(redis_server, data, **settings) -> TestClient:
    from service.app import create_app

    return TestClient(create_app(Settings(REDIS_URL=redis_server.url, SHADOWGT_DATA_DIR=data, **settings)))


def files_bytes(folder) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*.png"))


def wait_end(c, url, headers=None, timeout_s=180):
    return wait_for(lambda: (lambda s: s if s["status"] in ("finished", "failed", "canceled") else None)(
        c.get(url, headers=headers).json()), timeout_s, what=f"{url} to end")


def job_keys(redis_server, job_id):
    return sorted(k.decode() for k in redis_server.client().scan_iter(f"shadowgt:*{job_id}*"))


def test_quota_stops_a_job_and_refuses_new_ones_until_purged(redis_server, tmp_path):
    redis_server.client().flushall()
    data = tmp_path / "data"
    keys = {"SHADOWGT_API_KEYS": "k1,k2"}
    # One chunk's masks are well over 500 bytes: the first chunk uses the quota up.
    c = client_for(redis_server, data, SHADOWGT_QUOTA_BYTES_PER_KEY=500, SHADOWGT_CHUNKS_AHEAD=1, **keys)
    k1, k2 = {"X-API-Key": "k1"}, {"X-API-Key": "k2"}
    w = start_worker(stack_env(redis_server.url, data, SHADOWGT_RENDER_PROCESSES="1"), log=tmp_path / "w.log")
    try:
        job = c.post("/v1/jobs", json=TWO_CHUNKS, headers=k1).json()
        st = wait_end(c, job["status_url"], k1)
        assert st["status"] == "failed" and "quota_bytes_per_key is 500" in st["error"], st
        assert 0 < st["frames_done"] < 48
        q = JobQueue(redis_server.client())
        owner = q.summary(job["id"]).owner
        # What the quota counts is exactly what the job's files weigh on disk.
        assert q.bytes_used(owner) == files_bytes(data / "jobs" / job["id"]) > 500
        r = c.post("/v1/jobs", json=SMALL_JOB, headers=k1)
        assert r.status_code == 507 and r.json()["detail"][0]["loc"] == ["quota_bytes_per_key"], r.text
        assert c.post("/v1/jobs", json=SMALL_JOB, headers=k2).status_code == 202  # another key's quota
        # Purging gives the bytes back: the key may submit again.
        assert c.delete(f"{job['status_url']}?purge=true", headers=k1).status_code == 200
        assert q.bytes_used(owner) == 0
        assert c.post("/v1/jobs", json=SMALL_JOB, headers=k1).status_code == 202
    finally:
        stop_process(w)


def test_purge_removes_files_and_state_plain_delete_keeps_them(redis_server, tmp_path):
    redis_server.client().flushall()
    data = tmp_path / "data"
    c = client_for(redis_server, data)
    w = start_worker(stack_env(redis_server.url, data), log=tmp_path / "w.log")
    try:
        kept = c.post("/v1/jobs", json=SMALL_JOB).json()
        gone = c.post("/v1/jobs", json=SMALL_JOB).json()
        for j in (kept, gone):
            assert wait_end(c, j["status_url"])["status"] == "finished"
        assert c.delete(kept["status_url"]).status_code == 200
        r = c.delete(f"{gone['status_url']}?purge=true")
        assert r.status_code == 200 and r.json()["status"] == "finished"  # it had ended: cancel changes nothing
        assert c.get(gone["status_url"]).status_code == 404
        assert c.get(f"{gone['status_url']}/frames/0/mask.png").status_code == 404
        assert job_keys(redis_server, gone["id"]) == []
        assert [j["id"] for j in c.get("/v1/jobs").json()] == [kept["id"]]
        wait_for(lambda: not (data / "jobs" / gone["id"]).exists(), 60, what="the purged job's folder to go")
        # The plain DELETE is the contract's cancel: the ended job and its files stay.
        assert c.get(kept["status_url"]).json()["status"] == "finished"
        assert c.get(f"{kept['status_url']}/frames/0/mask.png").status_code == 200
        assert c.delete(f"{gone['status_url']}?purge=true").status_code == 404
        assert JobQueue(redis_server.client()).bytes_used("") == files_bytes(data / "jobs" / kept["id"]) > 0
    finally:
        stop_process(w)


def test_retention_purges_ended_jobs_and_their_keys_expire(redis_server, tmp_path):
    redis_server.client().flushall()
    data = tmp_path / "data"
    retention = {"SHADOWGT_RETENTION_DAYS": "0.00005", "SHADOWGT_SWEEP_INTERVAL_S": "1"}  # 4.3 s
    c = client_for(redis_server, data, **retention)
    w = start_worker(stack_env(redis_server.url, data, **retention), log=tmp_path / "w.log")
    try:
        old = c.post("/v1/jobs", json=SMALL_JOB).json()
        assert wait_end(c, old["status_url"])["status"] == "finished"
        ttl = redis_server.client().ttl(job_key(old["id"]))
        assert 0 < ttl <= 2 * 86400 + 5, ttl  # the retention plus the slack the sweep has
        time.sleep(5)
        # The next job's POST puts a sweep on the queue; the worker purges the old job, not the new one.
        new = c.post("/v1/jobs", json=SMALL_JOB).json()
        wait_for(lambda: c.get(old["status_url"]).status_code == 404, 60, what="the sweep to purge the old job")
        wait_for(lambda: not (data / "jobs" / old["id"]).exists(), 30, what="its folder to go")
        assert job_keys(redis_server, old["id"]) == []
        assert wait_end(c, new["status_url"])["status"] == "finished"
        assert (data / "jobs" / new["id"] / "masks").is_dir()
    finally:
        stop_process(w)


def test_a_nearly_full_data_directory_refuses_jobs_and_stops_running_ones(redis_server, tmp_path):
    redis_server.client().flushall()
    data = tmp_path / "data"
    huge = str(10**18)
    c = client_for(redis_server, data, SHADOWGT_MIN_FREE_DISK_BYTES=huge)
    r = c.post("/v1/jobs", json=SMALL_JOB)
    assert r.status_code == 507 and r.json()["detail"][0]["loc"] == ["data_dir"], r.text
    assert "min_free_disk_bytes" in r.json()["detail"][0]["msg"]
    # A worker that sees the disk nearly full stops the job with the reason.
    ok = client_for(redis_server, data)
    job = ok.post("/v1/jobs", json=SMALL_JOB).json()
    w = start_worker(stack_env(redis_server.url, data, SHADOWGT_MIN_FREE_DISK_BYTES=huge), log=tmp_path / "w.log")
    try:
        st = wait_end(ok, job["status_url"])
        assert st["status"] == "failed" and "min_free_disk_bytes" in st["error"] and st["frames_done"] == 0
    finally:
        stop_process(w)
