"""End to end: a real redis-server, the API (ASGI app), real worker processes, real POV-Ray."""

from __future__ import annotations

import csv
import io
import json
import os
import zipfile

import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from shadowgt.queue import chunk_frames_for
from shadowgt.settings import Settings
from tests.analytic import assert_exact_mask, reference_masks
from tests.conftest import make_request
from tests.stack import wait_for


CYLINDER_JOB = make_request(
    time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T20:00:00", "step_s": 1200},
    camera={"position_m": [2.0, -3.0, 1.6], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 50, "width_px": 128,
            "height_px": 96},
    output={"mask_method": "difference", "images": True},
)


def wait_job(client, job_id, timeout_s=240, until=("finished", "failed", "canceled")):
    return wait_for(lambda: (lambda s: s if s["status"] in until else None)(client.get(f"/v1/jobs/{job_id}").json()),
                    timeout_s, what=f"job {job_id} to reach {until}")


@pytest.mark.timeout(600)  # its own bounds: 240 s for the job, then downloads
def test_cylinder_sequence_end_to_end(stack):
    client, worker, data, tmp = stack
    r = client.post("/v1/jobs", json=CYLINDER_JOB)
    assert r.status_code == 202, r.text
    job = r.json()
    assert r.headers["location"] == job["status_url"] == f"/v1/jobs/{job['id']}"
    st = client.get(job["status_url"]).json()
    assert st["status"] == "queued" and st["frames_total"] == 16 and st["frames_done"] == 0
    assert st["request"]["camera"]["width_px"] == 128
    worker()
    worker()
    seen = set()

    def progressed():
        s = client.get(job["status_url"]).json()
        seen.add(s["frames_done"])
        return s if s["status"] == "finished" else None

    final = wait_for(progressed, 240, interval_s=0.05, what="the job to finish")
    assert final["frames_done"] == 16 and final["frames_failed"] == 0 and final["finished_at"]
    assert max(seen) == 16 and len(seen) >= 2, "frames_done must grow while the job runs"

    frames = client.get(f"{job['status_url']}/frames").json()
    assert [f["index"] for f in frames] == list(range(16))
    cam = CYLINDER_JOB["camera"]
    objects = CYLINDER_JOB["scene"]["objects"]
    for f in frames:
        assert f["status"] == "done"
        png = client.get(f["mask_url"])
        assert png.status_code == 200 and png.headers["content-type"] == "image/png"
        mask = np.asarray(Image.open(io.BytesIO(png.content))) > 127
        assert mask.sum() == f["shadow_pixels"]
        ref, sil = reference_masks(cam, objects, f["sun_azimuth_deg"], f["sun_apparent_elevation_deg"])
        assert_exact_mask(mask, ref, sil, f"frame {f['index']}")
        assert client.get(f["image_url"]).status_code == 200
        assert client.get(f["shadowless_url"]).status_code == 200

    z = client.get(f"{job['status_url']}/archive.zip")
    assert z.status_code == 200 and z.headers["content-type"] == "application/zip"
    zf = zipfile.ZipFile(io.BytesIO(z.content))
    names = set(zf.namelist())
    for sub in ("masks", "images", "shadowless"):
        assert {f"{sub}/{i:06d}.png" for i in range(16)} <= names
    assert {"frames.csv", "request.json"} <= names
    rows = list(csv.DictReader(io.StringIO(zf.read("frames.csv").decode())))
    assert len(rows) == 16 and rows[3]["time_utc"] == frames[3]["time_utc"]
    assert json.loads(zf.read("request.json"))["time"]["step_s"] == 1200
    # The data directory holds the same layout, frames.csv written when the job finished.
    assert (data / "jobs" / job["id"] / "frames.csv").is_file()
    assert client.get("/v1/jobs").json()[0]["id"] == job["id"]


def chunks_of(conn, job_id: str, frames_total: int) -> list:
    from rq.job import Job

    return [Job.fetch(f"{job_id}-{a:06d}", connection=conn) for a in range(0, frames_total, chunk_frames_for(frames_total))]


@pytest.mark.timeout(600)  # its own bounds: 120 + 240 + 120 s
def test_cancel_a_running_job_keeps_what_is_done(stack, redis_server):
    from rq.job import JobStatus as RqStatus

    client, worker, data, tmp = stack
    long_job = make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T19:00:00", "step_s": 30},
                            output={"mask_method": "exact", "images": False})
    job = client.post("/v1/jobs", json=long_job).json()
    worker()
    wait_for(lambda: client.get(job["status_url"]).json()["frames_done"] > 0, 120, interval_s=0.05,
             what="first frames")
    r = client.delete(job["status_url"])
    assert r.status_code == 200 and r.json()["status"] == "canceled"
    st = wait_job(client, job["id"])
    assert st["status"] == "canceled" and st["finished_at"]
    # Synchronise on RQ, not on time: once every chunk has ended (the running one stopped
    # between batches, the queued ones canceled or skipped), nothing can render any more.
    conn = redis_server.client()
    ended = {RqStatus.FINISHED, RqStatus.CANCELED, RqStatus.FAILED, RqStatus.STOPPED}
    wait_for(lambda: all(c.get_status() in ended for c in chunks_of(conn, job["id"], 481)), 120, interval_s=0.1,
             what="every chunk of the canceled job to end")
    after = client.get(job["status_url"]).json()
    done_then = after["frames_done"]
    # Only the chunk running at the cancel (one worker: one chunk) may end its batches.
    assert 0 < done_then <= chunk_frames_for(481) and after["frames_total"] == 481, after
    frames = client.get(f"{job['status_url']}/frames").json()
    done = [f for f in frames if f["status"] == "done"]
    assert len(done) == done_then
    # Every frame counted done has its mask; a batch cut by the cancel may have written a mask it
    # never recorded (POV-Ray is killed within 2 s, but a frame already written stays on disk).
    on_disk = {p.name for p in (data / "jobs" / job["id"] / "masks").glob("*.png")}
    assert {f"{f['index']:06d}.png" for f in done} <= on_disk
    assert client.get(done[0]["mask_url"]).status_code == 200
    names = zipfile.ZipFile(io.BytesIO(client.get(f"{job['status_url']}/archive.zip").content)).namelist()
    assert len([n for n in names if n.startswith("masks/")]) == done_then


def test_a_failing_povray_is_reported(stack):
    client, worker, data, tmp = stack
    fake = tmp / "povray-broken"
    fake.write_text("#!/bin/sh\necho 'Parse Error: simulated failure in the scene' >&2\nexit 1\n")
    fake.chmod(0o755)
    job = client.post("/v1/jobs", json=make_request(time={"start": "2012-06-23T15:00:00",
                                                          "end": "2012-06-23T15:02:00", "step_s": 60})).json()
    worker(SHADOWGT_POVRAY=str(fake))
    st = wait_job(client, job["id"])
    assert st["status"] == "failed"
    assert "simulated failure" in st["error"] and "every frame failed" in st["error"]
    frames = client.get(f"{job['status_url']}/frames").json()
    assert all(f["status"] == "failed" and "simulated failure" in f["error"] for f in frames)
    assert st["frames_failed"] == 3


def test_a_hanging_povray_is_killed_by_its_timeout(stack):
    import psutil

    client, worker, data, tmp = stack
    fake = tmp / "povray-hangs"
    # A shell whose child hangs: killing the shell alone would leave the child running.
    fake.write_text(f"#!/bin/sh\necho $$ >> {tmp}/hang.pids\nsleep 600\n")
    fake.chmod(0o755)
    job = client.post("/v1/jobs", json=make_request(time={"start": "2012-06-23T15:00:00",
                                                          "end": "2012-06-23T15:00:00", "step_s": 60})).json()
    # The stand-in records its pids outside its folder, which the sandbox would stop.
    worker(SHADOWGT_POVRAY=str(fake), SHADOWGT_POVRAY_TIMEOUT_S="1", SHADOWGT_SANDBOX="off")
    st = wait_job(client, job["id"], timeout_s=120)
    assert st["status"] == "failed" and "was killed" in st["error"]
    groups = {int(x) for x in (tmp / "hang.pids").read_text().split()}
    assert groups  # each POV-Ray started its own session: its pid is its process group

    def group_alive():
        alive = []
        for p in psutil.process_iter(["pid", "status"]):
            try:
                if os.getpgid(p.pid) in groups and p.info["status"] != psutil.STATUS_ZOMBIE:
                    alive.append(p.pid)
            except (ProcessLookupError, psutil.NoSuchProcess):
                pass
        return alive

    wait_for(lambda: not group_alive(), 10, what="POV-Ray's whole process group to die")


def test_night_only_job_finishes_without_rendering(stack):
    client, worker, data, tmp = stack
    job = client.post("/v1/jobs", json=make_request(time={"start": "2012-06-23T23:00:00",
                                                          "end": "2012-06-23T23:03:00", "step_s": 60})).json()
    worker(SHADOWGT_POVRAY="/nonexistent/povray")
    st = wait_job(client, job["id"])
    assert st["status"] == "finished" and st["frames_done"] == 4


def test_polar_night_job_is_empty_and_finished(stack):
    client, worker, data, tmp = stack
    req = make_request(location={"latitude_deg": 78.22, "longitude_deg": 15.65, "elevation_m": 10,
                                 "timezone": "Arctic/Longyearbyen"},
                       time={"start": "2021-12-21T00:00:00", "end": "2021-12-21T23:00:00", "step_s": 3600,
                             "skip_night": True})
    job = client.post("/v1/jobs", json=req).json()
    st = client.get(job["status_url"]).json()
    assert st["status"] == "finished" and st["frames_total"] == 0
    assert client.get(f"{job['status_url']}/frames").json() == []
    names = zipfile.ZipFile(io.BytesIO(client.get(f"{job['status_url']}/archive.zip").content)).namelist()
    assert sorted(names) == ["frames.csv", "request.json"]


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda r: r["camera"].update(hfov_deg=200), ["body", "camera", "hfov_deg"]),
        (lambda r: r["scene"]["objects"][0].update(heigth_m=1), ["body", "scene", "objects", 0, "cylinder", "heigth_m"]),
        (lambda r: r["time"].update(end="2012-06-22T10:00:00"), ["body", "time", "end"]),
        (lambda r: r["location"].update(timezone="Mars/Olympus"), ["body", "location", "timezone"]),
        (lambda r: r["time"].update(start="2011-04-03T02:30:00"), ["body", "time", "start"]),
        (lambda r: r["time"].update(step_s=0.001, end="2012-06-23T20:00:00"), ["body", "time", "step_s"]),
        (lambda r: r["time"].update(step_s=10, start="2012-01-01T00:00:00", end="2012-06-01T00:00:00"), ["body", "time"]),
    ],
)
def test_bad_requests_name_the_field(stack, mutate, field):
    client, *_ = stack
    req = make_request()
    mutate(req)
    r = client.post("/v1/jobs", json=req)
    assert r.status_code == 422, r.text
    locs = [e["loc"] for e in r.json()["detail"]]
    assert field in locs, locs
    assert all(e["msg"] for e in r.json()["detail"])


def test_non_json_body_is_a_4xx(stack):
    client, *_ = stack
    r = client.post("/v1/jobs", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422


@pytest.mark.parametrize("path", [
    "/v1/jobs/0123456789abcdef0123456789abcdef",
    "/v1/jobs/not-a-job",
    "/v1/jobs/..%2F..%2Fetc%2Fpasswd",
    "/v1/jobs/0123456789abcdef0123456789abcdef/frames",
    "/v1/jobs/0123456789abcdef0123456789abcdef/archive.zip",
    "/v1/jobs/0123456789abcdef0123456789abcdef/frames/0/mask.png",
    "/v1/nothing",
])
def test_unknown_jobs_and_odd_paths_are_404(stack, path):
    client, *_ = stack
    assert client.get(path).status_code == 404
    assert client.delete("/v1/jobs/0123456789abcdef0123456789abcdef").status_code == 404


def test_odd_frame_paths_of_a_real_job_are_404(stack):
    client, *_ = stack
    job = client.post("/v1/jobs", json=make_request()).json()
    base = job["status_url"]
    for p in ["/frames/0/mask.png", "/frames/0/evil.png", "/frames/-1/mask.png", "/frames/99999/mask.png",
              "/frames/0/..%2F..%2Frequest.json", "/frames/x/mask.png"]:
        r = client.get(base + p)
        assert r.status_code in (404, 422), (p, r.status_code)
        assert r.status_code != 200


def test_sun_endpoint(stack):
    client, *_ = stack
    loc = make_request()["location"]
    one = client.post("/v1/sun", json={"location": loc, "time": "2012-06-23T15:00:00"}).json()
    assert len(one) == 1 and one[0]["time_utc"] == "2012-06-23T20:00:00Z"
    rng = client.post("/v1/sun", json={"location": loc, "time": {"start": "2011-10-30T00:00:00",
                                                                  "end": "2011-10-30T23:00:00", "step_s": 3600}}).json()
    assert len(rng) == 25
    bad = client.post("/v1/sun", json={"location": {**loc, "latitude_deg": 91}, "time": "2012-06-23T15:00:00"})
    assert bad.status_code == 422 and ["body", "location", "latitude_deg"] in [e["loc"] for e in bad.json()["detail"]]


def test_healthz_reports_components(stack):
    client, *_ = stack
    h = client.get("/healthz")
    assert h.status_code == 200 and h.json()["redis"] and h.json()["povray"]


def test_redis_down_is_503_not_500(tmp_path):
    from service.app import create_app

    port = __import__("tests.stack", fromlist=["free_port"]).free_port()
    client = TestClient(create_app(Settings(REDIS_URL=f"redis://127.0.0.1:{port}/0", SHADOWGT_DATA_DIR=tmp_path)))
    r = client.get("/v1/jobs/0123456789abcdef0123456789abcdef")
    assert r.status_code == 503 and "Redis" in r.json()["detail"]
    assert client.post("/v1/jobs", json=make_request()).status_code == 503
    assert client.get("/healthz").status_code == 503


def test_archive_is_streamed_with_flat_memory(tmp_path):
    """A 60 MB archive of files streams with a few hundred kB in memory, and is a valid zip."""
    import tracemalloc

    from shadowgt.store import iter_zip

    rng = np.random.default_rng(0)
    member_bytes, members = 200_000, 300
    files = []
    for i in range(members):
        f = tmp_path / f"{i:06d}.png"
        f.write_bytes(rng.bytes(member_bytes))
        files.append(f)
    out = tmp_path / "archive.zip"
    tracemalloc.start()
    try:
        with open(out, "wb") as sink:
            largest = 0
            for chunk in iter_zip((f"masks/{f.name}", f) for f in files):
                largest = max(largest, len(chunk))
                sink.write(chunk)
                del chunk
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    total = members * member_bytes
    # Flat: a few members' worth at most, not the archive (60 MB).
    assert largest < 2 * member_bytes and peak < 5 * member_bytes, (largest, peak, total)
    with zipfile.ZipFile(out) as zf:
        assert zf.testzip() is None  # every member's CRC checks
        assert zf.namelist() == [f"masks/{f.name}" for f in files]
        assert zf.read("masks/000123.png") == files[123].read_bytes()


def test_openapi_lists_status_codes(stack):
    client, *_ = stack
    spec = client.get("/openapi.json").json()
    post = spec["paths"]["/v1/jobs"]["post"]["responses"]
    assert {"202", "422", "503"} <= set(post)
    get = spec["paths"]["/v1/jobs/{job_id}"]["get"]["responses"]
    assert {"200", "404", "503"} <= set(get)


def test_openapi_models_have_examples(stack):
    client, *_ = stack
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    for name in ("JobRequest", "JobAccepted", "JobPublic", "FrameWithAttached", "SunRequest", "Health"):
        assert schemas[name].get("examples"), name
    from shadowgt.request import JobRequest

    JobRequest.model_validate(schemas["JobRequest"]["examples"][0])
