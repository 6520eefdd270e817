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
    assert time.monotonic() - killed_at < ABANDONED_CHUNK_BOUND_S + 180
