"""Jobs timed by footage: the truth at the footage's own frames, overlays from the footage itself, a video.

The references: a footage-timed job's masks must equal those of an ``instants`` job at the same
instants (read from ``GET /v1/footage/{id}/times``), which is planned without the footage; an
overlay must equal the footage frame (decoded here with PyAV) pixel for pixel away from the
shadows and the objects' outlines; ``overlay.mp4`` is decoded here and compared with those frames.
Everything runs through the real stack (redis-server, a worker process, POV-Ray).
"""

from __future__ import annotations

import csv
import io
import subprocess
import sys
import zipfile
from pathlib import Path

import av
import numpy as np
import pandas as pd
import pytest
from PIL import Image
from scipy.ndimage import binary_dilation

from shadowgt.footage import iter_frames, probe
from tests.conftest import make_request
from tests.footage_media import psnr, write_video
from tests.stack import wait_for

pytestmark = pytest.mark.timeout(420)

W, H = 96, 72
FRAMES, EVERY = 50, 12
TAKEN = list(range(0, FRAMES, EVERY))
"""Footage frames a job with ``every_frames: 12`` takes: 0, 12, 24, 36, 48."""
SPEEDUP = 3600
"""The 25 frames/s video is a time-lapse: a frame every 144 s, 21:00 to 22:57 UTC (16:00-17:57 local)."""
SCENE = {"ground": {"color": [0.6, 0.6, 0.6]},
         "objects": [{"type": "box", "center_m": [0, 0, 0.6], "size_m": [0.6, 0.6, 1.2]}]}


def footage_request(time: dict, **camera) -> dict:
    req = make_request(camera={"width_px": W, "height_px": H, **camera}, scene=SCENE,
                       output={"mask_method": "exact", "images": False})
    req["time"] = time
    return req


def png_array(blob: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(blob)))


def ended(client, url: str, what: str) -> dict:
    st = wait_for(lambda: (lambda s: s if s.get("status") in ("finished", "failed", "canceled") else None)(
        client.get(url).json()), 240, what=what)
    assert st["status"] == "finished", (what, st)
    return st


@pytest.fixture()
def video(tmp_path) -> Path:
    return write_video(tmp_path / "cam.mp4", FRAMES, rate=25, size=(W, H), creation_time="2012-06-23T21:00:00Z")


def upload(client, path: Path, **fields) -> dict:
    r = client.post("/v1/footage", files={"file": (path.name, path.read_bytes())},
                    data={k: str(v) for k, v in fields.items()})
    assert r.status_code == 201, r.text
    return r.json()


def decoded_footage(path: Path) -> dict[int, np.ndarray]:
    info = probe(path, speedup=SPEEDUP)
    return dict(iter_frames(path, range(FRAMES), info=info))


def test_a_footage_timed_job_renders_at_the_footage_frames_and_overlays_them(stack, video, tmp_path):
    client, worker, data, _ = stack
    doc = upload(client, video, speedup=SPEEDUP)
    own = client.get(f"/v1/footage/{doc['id']}/times").json()
    r = client.post("/v1/jobs", json=footage_request({"footage": doc["id"], "every_frames": EVERY}))
    assert r.status_code == 202, r.text
    job = r.json()["id"]
    listed = client.post("/v1/jobs", json=footage_request({"instants": [own[n]["time_utc"] for n in TAKEN]}))
    assert listed.status_code == 202, listed.text
    worker()
    ended(client, f"/v1/jobs/{job}", "the footage-timed job")
    ended(client, f"/v1/jobs/{listed.json()['id']}", "the instants job")

    rows = client.get(f"/v1/jobs/{job}/frames").json()
    other = client.get(f"/v1/jobs/{listed.json()['id']}/frames").json()
    assert [row["footage_frame"] for row in rows] == TAKEN
    assert [pd.Timestamp(row["footage_time_utc"]) for row in rows] == [pd.Timestamp(own[n]["time_utc"]) for n in TAKEN]
    assert [row["time_utc"] for row in rows] == [row["time_utc"] for row in other]
    assert all(row["footage_frame"] is None for row in other)
    assert all(row["footage_overlay_url"] is None and row["footage_url"] is None for row in other)
    assert [row["footage_overlay_url"] for row in rows] == [f"/v1/jobs/{job}/frames/{i}/footage-overlay.png"
                                                            for i in range(len(TAKEN))]
    photo = client.get(rows[1]["footage_url"])
    assert photo.status_code == 200 and photo.headers["content-type"] == "image/jpeg"
    masks = []
    for i in range(len(TAKEN)):
        a = png_array(client.get(f"/v1/jobs/{job}/frames/{i}/mask.png").content)
        b = png_array(client.get(f"/v1/jobs/{listed.json()['id']}/frames/{i}/mask.png").content)
        assert a.any() and np.array_equal(a, b), i
        masks.append(a > 0)
    assert not np.array_equal(masks[0], masks[-1])  # the sun moves between the frames

    footage = decoded_footage(video)
    objects = png_array(client.get(f"/v1/jobs/{job}/objects.png").content) > 0
    assert objects.any()
    for i, n in enumerate(TAKEN):
        overlay = png_array(client.get(f"/v1/jobs/{job}/frames/{i}/footage-overlay.png").content)
        # Away from the shadows and the objects' outlines, the overlay is the footage frame itself, bit for bit.
        away = ~binary_dilation(masks[i] | objects, iterations=1)
        assert np.array_equal(overlay[away], footage[n][away]), i
        assert not np.array_equal(overlay[masks[i]], footage[n][masks[i]]), i  # the shadow is tinted
        other_n = TAKEN[(i + 1) % len(TAKEN)]
        assert not np.array_equal(overlay[away], footage[other_n][away])  # and it is that frame, not another

    with zipfile.ZipFile(io.BytesIO(client.get(f"/v1/jobs/{job}/archive.zip").content)) as zf:
        names = set(zf.namelist())
        assert {f"footage/{i:06d}.jpg" for i in range(len(TAKEN))} <= names
        assert {f"overlays/{i:06d}.png" for i in range(len(TAKEN))} <= names
        table = list(csv.DictReader(io.StringIO(zf.read("frames.csv").decode())))
    assert [int(r["footage_frame"]) for r in table] == TAKEN
    assert [r["footage_time_utc"] for r in table] == [row["footage_time_utc"] for row in rows]

    check_overlay_video(client, job, footage, masks, objects, tmp_path)
    check_evaluation_by_footage_frame(client, job, masks)
    r = client.post(f"/v1/jobs/{job}/footage", files={"frames": ("f.zip", b"PK\x05\x06" + b"\0" * 18)})
    assert r.status_code == 409 and "timed by footage" in r.text


def check_overlay_video(client, job: str, footage, masks, objects, tmp_path) -> None:
    """overlay.mp4 decodes to the job's frame count, and its frames lie on the footage away from the shadow."""
    def state():
        r = client.get(f"/v1/jobs/{job}/overlay.mp4")
        return r if r.status_code == 200 else None

    r = wait_for(state, 120, what="the overlay video")
    assert r.headers["content-type"] == "video/mp4"
    path = tmp_path / "overlay.mp4"
    path.write_bytes(r.content)
    from av.video.reformatter import VideoReformatter

    rgb = VideoReformatter()  # not PyAV's per-thread one, which a later fork in this process would inherit
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        assert s.codec_context.name == "h264"
        frames = [rgb.reformat(f, format="rgb24").to_ndarray() for f in c.decode(s)]
        rate = float(s.average_rate)
    del rgb
    assert len(frames) == len(TAKEN)
    # The sampled rate: 5 frames over 48/25 s of video is 2.08 frames/s (from 1 to 30).
    assert rate == pytest.approx(4 / (48 / 25), rel=1e-3)
    for i, n in enumerate(TAKEN):
        away = ~binary_dilation(masks[i] | objects, iterations=3)
        assert frames[i].shape == (H, W, 3)
        right = psnr(frames[i][away], footage[n][away])
        wrong = psnr(frames[i][away], footage[TAKEN[(i + 2) % len(TAKEN)]][away])
        assert right > 30 and right > wrong + 6, (i, right, wrong)
        inside = masks[i] & ~binary_dilation(~masks[i], iterations=2)
        if inside.sum() > 20:  # tinted towards red where the shadow is
            assert frames[i][inside][:, 0].mean() > footage[n][inside][:, 0].mean() + 20, i
    fast = client.get(f"/v1/jobs/{job}/overlay.mp4", params={"fps": "10"})
    assert fast.status_code == 200, fast.text
    (tmp_path / "fast.mp4").write_bytes(fast.content)
    retimed = probe(tmp_path / "fast.mp4", start="2012-06-23T21:00:00Z")
    assert retimed.frames == len(TAKEN) and retimed.fps == pytest.approx(10.0)
    for bad in ("0", "-1", "241", "fast"):
        r = client.get(f"/v1/jobs/{job}/overlay.mp4", params={"fps": bad})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "fps"], (bad, r.text)


def check_evaluation_by_footage_frame(client, job: str, masks) -> None:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for i in (1, 3):
            out = io.BytesIO()
            Image.fromarray(masks[i].astype(np.uint8) * 255).save(out, format="PNG")
            zf.writestr(f"footage_{TAKEN[i]:06d}.png", out.getvalue())
    r = client.post(f"/v1/jobs/{job}/evaluate", files={"predictions": ("p.zip", buf.getvalue())})
    assert r.status_code == 202, r.text
    report = ended(client, r.json()["status_url"], "the evaluation")["result"]
    assert [f["name"] for f in report["frames"]] == ["footage_000012.png", "footage_000036.png"]
    assert report["overall"]["iou"] == 1.0
    bad = io.BytesIO()
    with zipfile.ZipFile(bad, "w") as zf:
        zf.writestr("footage_000005.png", b"x")
    r = client.post(f"/v1/jobs/{job}/evaluate", files={"predictions": ("p.zip", bad.getvalue())})
    assert r.status_code == 422, r.text
    [err] = r.json()["detail"]
    assert err["loc"] == ["body", "predictions", "footage_000005.png"] and "not one of this job's" in err["msg"], err


def test_a_footage_timed_job_needs_the_footages_size_and_a_known_footage(stack, video):
    client, *_ = stack
    fid = upload(client, video, speedup=SPEEDUP)["id"]
    for camera, field in (({"width_px": W + 2}, "width_px"), ({"height_px": H - 2}, "height_px")):
        r = client.post("/v1/jobs", json=footage_request({"footage": fid}, **camera))
        assert r.status_code == 422, r.text
        [err] = r.json()["detail"]
        assert err["loc"] == ["body", "camera", field] and f"{W}×{H}" in err["msg"], err
    r = client.post("/v1/jobs", json=footage_request({"footage": "0" * 32}))
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "time", "footage"], r.text
    assert "POST /v1/footage" in r.json()["detail"][0]["msg"]
    r = client.post("/v1/jobs", json=footage_request({"footage": "/etc/passwd"}))
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "time", "footage"], r.text
    r = client.post("/v1/previews", json={"request": footage_request({"footage": fid, "every_s": 600}),
                                          "frame_index": 1})
    assert r.status_code == 202, r.text


def test_post_sun_takes_a_footage_time_with_its_offset_and_part(stack, video):
    client, *_ = stack
    fid = upload(client, video, speedup=SPEEDUP)["id"]
    own = client.get(f"/v1/footage/{fid}/times").json()
    loc = make_request()["location"]
    r = client.post("/v1/sun", json={"location": loc, "time": {
        "footage": fid, "every_s": 600, "start": "2012-06-23T16:30:00", "clock_offset_s": -30.5}})
    assert r.status_code == 200, r.text
    rows = r.json()
    # From 16:30 local (21:30 UTC): frame 13 (21:31:12, a frame every 144 s), then the first frame at or
    # after each 600 s from it.
    t = [144 * k for k in range(FRAMES)]
    want = sorted({next(k for k in range(FRAMES) if t[k] >= t[13] + 600 * j)
                   for j in range(20) if t[13] + 600 * j <= t[-1]})
    assert [row["footage_frame"] for row in rows] == want
    for row in rows:
        own_t = pd.Timestamp(own[row["footage_frame"]]["time_utc"])
        assert pd.Timestamp(row["footage_time_utc"]) == own_t
        assert pd.Timestamp(row["time_utc"]) == own_t - pd.Timedelta(seconds=30.5)


def test_the_cli_renders_at_a_footage_and_matches_an_instants_render(video, tmp_path):
    import shadowgt

    req = footage_request({"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:00:00", "step_s": 60,
                           "clock_offset_s": 12.0})
    path = tmp_path / "req.json"
    import json

    path.write_text(json.dumps(req))
    out = tmp_path / "cli"
    p = subprocess.run([sys.executable, "-m", "shadowgt.cli", "render", str(path), "--out", str(out),
                        "--footage", str(video), "--every-s", "1800", "--speedup", str(SPEEDUP)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    table = list(csv.DictReader(open(out / "frames.csv")))
    # Every 1800 s of a frame every 144 s: frames 0, 13, 25, 38 (the first at or after each half hour).
    assert [int(r["footage_frame"]) for r in table] == [0, 13, 25, 38]
    assert all((out / "overlays" / f"{i:06d}.png").is_file() for i in range(4)) and (out / "overlay.mp4").is_file()
    listed = footage_request({"instants": [r["time_utc"] for r in table]})
    ref = shadowgt.render(listed, tmp_path / "instants")
    for i in range(4):
        a = png_array((out / "masks" / f"{i:06d}.png").read_bytes())
        b = png_array(ref.mask_path(i).read_bytes())
        assert np.array_equal(a, b), i
    own = probe(video, speedup=SPEEDUP).time_utc_ns
    from shadowgt.footage.info import iso_utc

    assert [r["footage_time_utc"] for r in table] == [iso_utc(pd.Timestamp(int(own[n]), unit="ns", tz="UTC"))
                                                      for n in (0, 13, 25, 38)]
    # The offset kept from the request's time: the sun's instant is the footage's + 12 s.
    assert pd.Timestamp(table[1]["time_utc"]) - pd.Timestamp(table[1]["footage_time_utc"]) == pd.Timedelta(seconds=12)
    bad = subprocess.run([sys.executable, "-m", "shadowgt.cli", "render", str(path), "--out", str(tmp_path / "x"),
                          "--every-s", "60"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--footage" in bad.stderr


FORK_AFTER_DECODE = """
import sys
from pathlib import Path
sys.path.insert(0, {root!r})
import shadowgt
from shadowgt.footage import iter_frames, probe
from tests.conftest import make_request
from tests.footage_media import write_video

video = write_video(Path({tmp!r}) / "v.mp4", 5)
frames = [rgb for _, rgb in iter_frames(video, range(5), info=probe(video))]
req = make_request(camera={{"width_px": 32, "height_px": 24}})
req["time"] = {{"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:01:00", "step_s": 60}}
result = shadowgt.render(req, Path({tmp!r}) / "out", processes=2)
print("rendered", len(result.frames))
"""


def test_decoding_footage_leaves_nothing_that_hangs_a_later_render(tmp_path):
    # PyAV's per-thread reformatter, left by a decode, is freed in every child forked later that runs
    # Python before exec (POV-Ray's preexec_fn), where swscale's threads are gone: the child hangs.
    script = FORK_AFTER_DECODE.format(root=str(Path(__file__).resolve().parent.parent), tmp=str(tmp_path))
    try:
        p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail("a render after a decode hung (a forked child freeing PyAV's per-thread reformatter)")
    assert p.returncode == 0 and "rendered 2" in p.stdout, p.stderr[-2000:]


def test_the_overlay_kind_makes_day_night_and_reused_frames_from_their_own_footage(tmp_path):
    """The footage-overlay kind of truth, through the library, on stills: every frame's overlay is its own
    footage frame (decoded here) away from its shadow; night frames too; a frame reusing an earlier one's
    mask (``output.reuse_tolerance_px``) still shows its own footage."""
    import shadowgt

    from tests.footage_media import still, zip_of

    clock = ["12:00:00", "12:00:20", "12:00:40", "12:01:00", "16:00:00", "22:00:00", "23:30:00"]
    stills = zip_of(tmp_path / "lapse.zip", {f"{k}.jpg": still(k, size=(W, H), date_time=f"2012:06:23 {t}",
                                                               offset="-05:00") for k, t in enumerate(clock)})
    req = footage_request({"footage": str(stills)})
    req["output"]["reuse_tolerance_px"] = 10.0
    result = shadowgt.render(req, tmp_path / "out")
    table = result.frames
    assert (table["status"] == "done").all() and table["footage_frame"].tolist() == list(range(len(clock)))
    night = table["sun_apparent_elevation_deg"] <= 0
    reused = table["reused_from"].notna()
    assert night.sum() == 2 and reused.any(), table[["sun_apparent_elevation_deg", "reused_from"]]
    footage = dict(iter_frames(stills, range(len(clock)), info=probe(stills)))
    objects = png_array((tmp_path / "out" / "objects.png").read_bytes()) > 0
    for i, row in table.iterrows():
        n = int(row["footage_frame"])
        overlay = png_array((tmp_path / "out" / "overlays" / f"{i:06d}.png").read_bytes())
        mask = png_array(result.mask_path(i).read_bytes()) > 0
        away = ~binary_dilation(mask | objects, iterations=1)
        assert np.array_equal(overlay[away], footage[n][away]), (i, n, row["reused_from"])
        assert mask.any() != night[i]
        photo = np.asarray(Image.open(tmp_path / "out" / "footage" / f"{i:06d}.jpg"))
        assert psnr(photo, footage[n]) > 30, i
