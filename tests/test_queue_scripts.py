"""Job state's Lua scripts against the real redis-server: each report counts once.

A retried chunk reports its frames again, and a chunk whose first try was taken
for dead may end twice; the counters must not move for a repeat, or a job
would count frames twice or finish before its last chunk.
"""

from __future__ import annotations

import pytest

from shadowgt.queue import JobQueue, JobStatus, new_job_id


@pytest.fixture()
def queue(redis_server):
    redis_server.client().flushall()
    return JobQueue(redis_server.client())


def make_job(q: JobQueue, frames_total: int, chunk_frames: int) -> str:
    job_id = new_job_id()
    q.create(job_id, {"note": "no worker runs these chunks"}, frames_total, chunk_frames=chunk_frames)
    return job_id


def test_a_frame_reported_twice_counts_once(queue):
    job_id = make_job(queue, 3, 3)
    for _ in range(2):
        queue.record_frame(job_id, 0, "done", 17)
        queue.record_frame(job_id, 1, "failed", 0, "POV-Ray crashed")
    st = queue.get(job_id)
    assert (st.frames_done, st.frames_failed) == (1, 1)
    assert queue.frame_results(job_id)[0] == ("done", 17, "", None)


def test_a_retried_frame_moves_between_counters(queue):
    job_id = make_job(queue, 3, 3)
    queue.record_frame(job_id, 2, "failed", 0, "garbage")
    queue.record_frame(job_id, 2, "done", 5)  # the retry rendered it
    queue.record_frame(job_id, 2, "done", 5)  # and a late report of the same result
    st = queue.get(job_id)
    assert (st.frames_done, st.frames_failed) == (1, 0)
    assert queue.frame_results(job_id)[2] == ("done", 5, "", None)


def test_a_chunk_ended_twice_does_not_end_the_job_early(queue):
    job_id = make_job(queue, 72, 24)  # chunks 0, 24 and 48
    assert queue.chunk_ended(job_id, 0) is False
    assert queue.chunk_ended(job_id, 0) is False
    assert queue.chunk_ended(job_id, 24) is False
    assert queue.chunk_ended(job_id, 24) is False  # without the guard, this would be the "last" one
    assert queue.chunk_ended(job_id, 48) is True
    # A late repeat of any chunk, the last included, does not end the job a second time.
    assert [queue.chunk_ended(job_id, c) for c in (0, 24, 48)] == [False, False, False]
    assert int(queue.redis.hget(f"shadowgt:job:{job_id}", "chunks_ended")) == 3


def test_chunks_of_different_jobs_do_not_mix(queue):
    a, b = make_job(queue, 48, 24), make_job(queue, 48, 24)
    assert queue.chunk_ended(a, 0) is False
    assert queue.chunk_ended(b, 0) is False
    assert queue.chunk_ended(b, 24) is True
    assert queue.chunk_ended(a, 24) is True


def test_an_ended_job_keeps_its_status(queue):
    job_id = make_job(queue, 24, 24)
    assert queue.set_status(job_id, JobStatus.running)
    assert queue.set_status(job_id, JobStatus.canceled)
    # A chunk that finishes after the cancel must not bring the job back.
    assert not queue.set_status(job_id, JobStatus.finished)
    st = queue.get(job_id)
    assert st.status is JobStatus.canceled and st.finished_at


def test_chunks_grow_with_the_job_up_to_their_cap(queue, redis_server):
    from rq import Queue

    from shadowgt.queue import CHUNK_FRAMES, CHUNK_FRAMES_MAX, RENDER_QUEUE, chunk_frames_for, job_key

    conn = redis_server.client()
    for frames_total, per in ((100, CHUNK_FRAMES), (1000, 63), (17_640, CHUNK_FRAMES_MAX)):
        assert chunk_frames_for(frames_total) == per
        job_id = new_job_id()
        queue.create(job_id, {"note": "no worker runs these chunks"}, frames_total)
        assert int(conn.hget(job_key(job_id), "chunk_frames")) == per
        assert int(conn.hget(job_key(job_id), "chunks_total")) == -(-frames_total // per)
        first = [j for j in Queue(RENDER_QUEUE, connection=conn).get_jobs() if j.id.startswith(job_id)][:2]
        assert [j.args[1:] for j in first] == [(0, per), (per, 2 * per)], [j.args for j in first]
