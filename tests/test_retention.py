"""Retention never deletes a queued or running job (issue 24, item 2), against a real redis-server.

The sweep (``worker.jobs.sweep``) runs here in the test's own process, as a worker's RQ job would
run it, with the clock moved 40 days on: every job below was created before the cutoff, so only
its status decides whether the sweep may purge it.
"""

from __future__ import annotations

import time

import pytest

from shadowgt.queue import JobQueue, JobStatus, job_key
from shadowgt.settings import get_settings
from worker.jobs import sweep

DAY_S = 86400.0


@pytest.fixture()
def sweep_env(redis_server, tmp_path, monkeypatch):
    redis_server.client().flushall()
    data = tmp_path / "data"
    monkeypatch.setenv("REDIS_URL", redis_server.url)
    monkeypatch.setenv("SHADOWGT_DATA_DIR", str(data))
    monkeypatch.setenv("SHADOWGT_RETENTION_DAYS", "30")
    get_settings.cache_clear()
    yield JobQueue(redis_server.client()), data
    get_settings.cache_clear()


def job_with_files(q: JobQueue, data, job_id: str, status: JobStatus) -> None:
    q.create(job_id, {"time": {}, "output": {}}, 48, retention_s=30 * DAY_S)
    masks = data / "jobs" / job_id / "masks"
    masks.mkdir(parents=True)
    (masks / "000000.png").write_bytes(b"\x89PNG stand-in")
    if status is not JobStatus.queued:
        q.set_status(job_id, status)


def test_the_sweep_purges_ended_jobs_and_never_an_active_one(sweep_env):
    q, data = sweep_env
    ids = {status: f"{k:032x}" for k, status in enumerate(JobStatus, start=1)}
    for status, job_id in ids.items():
        job_with_files(q, data, job_id, status)
    assert q.status(ids[JobStatus.running]) is JobStatus.running

    got = sweep(now_s=time.time() + 40 * DAY_S)

    ended = {JobStatus.finished, JobStatus.failed, JobStatus.canceled}
    assert got["purged"] == len(ended), got
    for status, job_id in ids.items():
        if status in ended:
            assert not q.redis.exists(job_key(job_id)), status
            assert not (data / "jobs" / job_id).exists(), status
        else:
            # Queued or running past the cutoff: its state, its place in the owner's active set and its files stay.
            assert q.status(job_id) is status
            assert q.active_jobs("") == 2
            assert (data / "jobs" / job_id / "masks" / "000000.png").is_file(), status
    assert sorted(q.ended_before(time.time() + DAY_S)) == sorted([ids[JobStatus.queued], ids[JobStatus.running]])


def test_the_sweep_keeps_ended_jobs_within_their_retention(sweep_env):
    q, data = sweep_env
    job_id = f"{7:032x}"
    job_with_files(q, data, job_id, JobStatus.finished)
    assert sweep(now_s=time.time() + 29 * DAY_S)["purged"] == 0
    assert q.status(job_id) is JobStatus.finished and (data / "jobs" / job_id).is_dir()
