"""Cancel stops running POV-Ray (issue 14, "Also"): with a real worker on a long job, after
``DELETE /v1/jobs/{id}`` the worker's POV-Ray processes are gone within 2 s and no frame that
ends after the cancel is recorded; the worker then takes the next job as usual."""

from __future__ import annotations

import time

from shadowgt.queue import JobQueue, JobStatus
from tests.conftest import make_request
from tests.proctree import povray_below
from tests.stack import wait_for

CANCEL_BOUND_S = 2.0

# 181 frames of 320 × 240 with images and anti-aliasing: one POV-Ray batch of 8 frames takes
# about 8 s on this machine, so a cancel that waited for the batch would take seconds.
LONG_JOB = make_request(time={"start": "2012-06-23T12:00:00", "end": "2012-06-23T15:00:00", "step_s": 60},
                        camera={"width_px": 320, "height_px": 240},
                        output={"mask_method": "exact", "images": True, "antialias": True})
SHORT_JOB = make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:00:00", "step_s": 60},
                         camera={"width_px": 32, "height_px": 24})


def recorded(conn, job_id: str) -> int:
    """Frames with a recorded result (done or failed)."""
    return int((JobQueue(conn).frame_arrays(job_id).status != 0).sum())


def test_cancel_kills_running_povray_within_2_s_and_records_nothing_after(stack, redis_server):
    client, worker, data, tmp = stack
    job = client.post("/v1/jobs", json=LONG_JOB).json()
    w = worker(SHADOWGT_RENDER_PROCESSES="2")
    wait_for(lambda: povray_below(w.pid), 90, interval_s=0.1, what="POV-Ray to start")
    time.sleep(1.0)  # well inside the first batches
    assert povray_below(w.pid), "POV-Ray ended before the cancel: the job is too short to test this"
    r = client.delete(job["status_url"])
    t0 = time.monotonic()
    assert r.status_code == 200 and r.json()["status"] == "canceled"
    conn = redis_server.client()
    recorded_at_cancel = recorded(conn, job["id"])
    wait_for(lambda: not povray_below(w.pid), CANCEL_BOUND_S, interval_s=0.05, what="POV-Ray to be killed")
    took_s = time.monotonic() - t0
    print(f"cancel → no POV-Ray left: {took_s:.2f} s")
    time.sleep(3)  # a batch that was not stopped would record its frames now
    assert recorded(conn, job["id"]) == recorded_at_cancel
    st = client.get(job["status_url"]).json()
    assert st["status"] == "canceled" and st["frames_done"] + st["frames_failed"] == recorded_at_cancel
    assert st["frames_done"] < st["frames_total"]
    assert not povray_below(w.pid)
    # The worker is fine: the next job renders.
    nxt = client.post("/v1/jobs", json=SHORT_JOB).json()
    wait_for(lambda: client.get(nxt["status_url"]).json()["status"] == "finished", 120, what="the next job")
    assert w.poll() is None


def test_a_canceled_job_records_no_more_frames(stack, redis_server):
    """The recording script itself refuses a canceled job, so a frame that ends in the moment
    between the cancel and the chunk noticing it is dropped, never counted."""
    client, worker, data, tmp = stack
    q = JobQueue(redis_server.client())
    job = client.post("/v1/jobs", json=make_request()).json()  # no worker: it stays queued
    q.record_frame(job["id"], 0, "done", 10)
    q.cancel(job["id"])
    q.record_frame(job["id"], 1, "done", 10)
    q.record_frame(job["id"], 2, "failed", 0, "x")
    st = q.get(job["id"])
    assert st.status is JobStatus.canceled and (st.frames_done, st.frames_failed) == (1, 0)
    assert sorted(q.frame_results(job["id"])) == [0]
