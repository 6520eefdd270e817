"""Rendered shadows over real footage: overlays, the objects' silhouette, backdrops for previews, footage uploads.

The references: an overlay must equal the footage pixel for pixel outside the
tint and the outlines, the tint must be the blend computed here, and outlines
are the inner boundary computed here with numpy (4-neighbours); the objects'
silhouette is compared with the analytic ray cast of ``tests/analytic.py``.
Uploads go through the real stack (redis-server, a worker process, POV-Ray).
"""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest
from PIL import Image

from shadowgt import settings as cfg
from shadowgt.overlay import footage_overlay, objects_request, objects_silhouette
from tests.analytic import boundary_band, reference_masks
from tests.conftest import make_request
from tests.stack import wait_for

W, H = 128, 96


def inner_boundary(mask: np.ndarray) -> np.ndarray:
    """Pixels of ``mask`` with a 4-neighbour outside it (the image's edge is no boundary)."""
    p = np.pad(mask, 1, mode="edge")
    neighbours_out = ~p[:-2, 1:-1] | ~p[2:, 1:-1] | ~p[1:-1, :-2] | ~p[1:-1, 2:]
    return mask & neighbours_out


def noise_frame(seed: int, w: int = W, h: int = H) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def encode(a: np.ndarray, fmt: str = "PNG", **kw) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format=fmt, **kw)
    return buf.getvalue()


def zip_of(files: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return buf.getvalue()


def check_overlay(overlay, frame, shadow, objects):
    """The overlay's contract, against the independent references above."""
    tint = np.asarray(cfg.FOOTAGE_TINT_RGB)
    outline = inner_boundary(objects)
    shadow_edge = inner_boundary(shadow)
    touched = shadow | outline
    assert (overlay[~touched] == frame[~touched]).all(), "outside the tint and outlines the footage is unchanged"
    inside = shadow & ~shadow_edge & ~outline
    blend = np.round(frame[inside] * (1 - cfg.FOOTAGE_TINT_ALPHA) + tint * cfg.FOOTAGE_TINT_ALPHA)
    assert (overlay[inside] == blend).all()
    assert (overlay[outline] == cfg.FOOTAGE_OUTLINE_RGB).all()
    assert (overlay[shadow_edge & ~outline] == tint).all()


def test_overlay_equals_the_footage_outside_tint_and_outlines():
    frame = noise_frame(1)
    yy, xx = np.mgrid[:H, :W]
    shadow = (xx - 40) ** 2 + (yy - 60) ** 2 < 18 ** 2
    objects = (abs(xx - 90) < 12) & (yy > 20) & (yy < 80)
    out = footage_overlay(frame, shadow.astype(np.uint8) * 255, objects)
    assert out.shape == frame.shape and out.dtype == np.uint8
    check_overlay(out, frame, shadow, objects)
    assert (out != frame).any(axis=2).sum() > 0.9 * shadow.sum()
    # Grey footage becomes RGB; nothing outside changes either.
    grey = frame[..., 0]
    check_overlay(footage_overlay(grey, shadow, objects), np.repeat(grey[..., None], 3, 2), shadow, objects)
    with pytest.raises(ValueError):
        footage_overlay(frame, shadow[:-1], objects)


def test_objects_silhouette_matches_the_analytic_ray_cast(tmp_path):
    from worker.footage import render_objects_mask

    objects = [{"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 0.15, "height_m": 1.0, "color": [0.9, 0.8, 0.2]},
               {"type": "box", "center_m": [0.8, 0.6, 0.25], "size_m": [0.4, 0.3, 0.5], "yaw_deg": 20,
                "color": [0.1, 0.1, 0.1]}]
    req = make_request(scene={"ground": {"color": [0.6, 0.6, 0.6]}, "objects": objects})
    # The request that renders it: red objects on a black ground, whatever the colours were.
    red = objects_request(req)
    assert all(o["color"] == [1.0, 0.0, 0.0] for o in red["scene"]["objects"]) and red["output"]["images"]
    assert red["scene"]["ground"]["color"] == [0.0, 0.0, 0.0]
    got = render_objects_mask(req, tmp_path / "objects")
    _, truth = reference_masks(req["camera"], objects, 180.0, 45.0)
    band = boundary_band(truth)
    assert truth.sum() > 500
    assert (got[~band] == truth[~band]).all()


def test_silhouette_of_a_tree_counts_trunk_and_crown():
    req = make_request(scene={"objects": [{"type": "tree", "base_m": [0, 0, 0], "trunk_radius_m": 0.1,
                                           "trunk_height_m": 1, "crown_radius_m": 0.5, "crown_height_m": 1}]})
    tree = objects_request(req)["scene"]["objects"][0]
    assert tree["trunk_color"] == tree["crown_color"] == [1.0, 0.0, 0.0]
    # Red in the light and in the shade; the sky (shadowgt.scene.SKY_COLOR) and black ground are not objects.
    px = np.array([[[230, 0, 0], [124, 0, 0], [140, 179, 242], [0, 0, 0]]], np.uint8)
    assert objects_silhouette(px).tolist() == [[True, True, False, False]]


# --- the service ------------------------------------------------------------------------

JOB = make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:02:00", "step_s": 60},
                   output={"mask_method": "exact", "images": True})


def finished_job(client, worker) -> str:
    r = client.post("/v1/jobs", json=JOB)
    assert r.status_code == 202, r.text
    job_id = r.json()["id"]
    worker()
    wait_for(lambda: client.get(f"/v1/jobs/{job_id}").json()["status"] == "finished", 120, what="the job")
    return job_id


def test_footage_upload_overlays_and_archive(stack):
    client, worker, data, tmp = stack
    job_id = finished_job(client, worker)
    frames = {0: noise_frame(10), 2: noise_frame(12)}
    jpeg = encode(frames[2], "JPEG", quality=95)
    up = zip_of({"000000.png": encode(frames[0]), "footage/000002.jpg": jpeg, "__MACOSX/._000000.png": b"junk",
                 ".DS_Store": b"x"})
    r = client.post(f"/v1/jobs/{job_id}/footage", files={"frames": ("f.zip", up, "application/zip")})
    assert r.status_code == 202, r.text
    assert r.json()["frames"] == 2
    st = wait_for(lambda: (lambda s: s if s["status"] in ("finished", "failed") else None)(
        client.get(f"/v1/jobs/{job_id}/footage").json()), 120, what="the overlays")
    assert st["status"] == "finished" and st["overlays_done"] == 2 and st["errors"] == [], st
    objects = np.asarray(Image.open(io.BytesIO(client.get(f"/v1/jobs/{job_id}/objects.png").content))) > 127
    assert objects.sum() > 100
    frames[2] = np.asarray(Image.open(io.BytesIO(jpeg)).convert("RGB"))  # what the JPEG decodes to
    for i, frame in frames.items():
        r = client.get(f"/v1/jobs/{job_id}/frames/{i}/footage-overlay.png")
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        overlay = np.asarray(Image.open(io.BytesIO(r.content)).convert("RGB"))
        mask = np.asarray(Image.open(io.BytesIO(client.get(f"/v1/jobs/{job_id}/frames/{i}/mask.png").content))) > 127
        assert mask.sum() > 50
        check_overlay(overlay, frame, mask, objects)
    assert client.get(f"/v1/jobs/{job_id}/frames/1/footage-overlay.png").status_code == 404
    with zipfile.ZipFile(io.BytesIO(client.get(f"/v1/jobs/{job_id}/archive.zip").content)) as zf:
        names = set(zf.namelist())
        assert {"footage/000000.png", "footage/000002.jpg", "overlays/000000.png", "overlays/000002.png"} <= names
        assert "footage/000001.png" not in names and "overlays/000001.png" not in names
        assert zf.read("footage/000002.jpg") == jpeg  # stored as uploaded
        assert "masks/000000.png" in names


@pytest.mark.parametrize("case", ["wrong_size", "not_an_image", "bad_name", "out_of_range", "duplicate", "gif",
                                  "not_a_zip", "empty", "arabic_indic_digits"])
def test_bad_footage_is_a_422_naming_the_file(stack, case):
    client, worker, data, tmp = stack
    # A canceled job has ended: the upload is checked (no worker needed for that).
    job_id = client.post("/v1/jobs", json=JOB).json()["id"]
    assert client.delete(f"/v1/jobs/{job_id}").json()["status"] == "canceled"
    good = encode(noise_frame(3))
    files, name = {
        "wrong_size": ({"000000.png": good, "000001.png": encode(noise_frame(4, W + 1, H))}, "000001.png"),
        "not_an_image": ({"000000.png": b"this is no picture"}, "000000.png"),
        "bad_name": ({"frame-0.png": good}, "frame-0.png"),
        "out_of_range": ({"000003.png": good}, "000003.png"),
        "duplicate": ({"000000.png": good, "footage/000000.jpg": encode(noise_frame(3), "JPEG")}, "footage/000000.jpg"),
        "gif": ({"000000.png": encode(noise_frame(3), "GIF")}, "000000.png"),
        "not_a_zip": (None, None),
        "empty": ({}, None),
        "arabic_indic_digits": ({"\u0660" * 6 + ".png": good}, "\u0660" * 6 + ".png"),  # ٠٠٠٠٠٠.png: [0-9] only
    }[case]
    body = b"PK\x03\x04 truncated" if files is None else zip_of(files)
    r = client.post(f"/v1/jobs/{job_id}/footage", files={"frames": ("f.zip", body, "application/zip")})
    assert r.status_code == 422, r.text
    loc = r.json()["detail"][0]["loc"]
    assert loc[:2] == ["body", "frames"]
    if name:
        assert loc[2] == name, loc
    assert not (data / "jobs" / job_id / "footage").exists(), "nothing is stored from a bad upload"


def test_footage_needs_an_ended_job(stack):
    client, worker, data, tmp = stack
    r = client.post("/v1/jobs", json=JOB)  # no worker: it stays queued
    up = zip_of({"000000.png": encode(noise_frame(3))})
    r = client.post(f"/v1/jobs/{r.json()['id']}/footage", files={"frames": ("f.zip", up, "application/zip")})
    assert r.status_code == 409


def upload_asset(client, data: bytes, name: str) -> str:
    r = client.post("/v1/assets", files={"file": (name, data, "application/octet-stream")})
    assert r.status_code in (200, 201), r.text
    return r.json()["id"]


def test_preview_backdrop_overlay(stack):
    client, worker, data, tmp = stack
    # The camera is 256×192: the preview keeps it (at most 512 px a side), so the backdrop is not resampled.
    req = make_request(camera={"width_px": 256, "height_px": 192})
    backdrop = noise_frame(21, 256, 192)
    aid = upload_asset(client, encode(backdrop), "frame.png")
    r = client.post("/v1/previews", json={"request": req, "frame_index": 0, "backdrop": aid})
    assert r.status_code == 202, r.text
    worker()
    st = wait_for(lambda: (lambda s: s if s["status"] in ("finished", "failed") else None)(
        client.get(r.json()["status_url"]).json()), 120, what="the preview")
    assert st["status"] == "finished", st
    over = np.asarray(Image.open(io.BytesIO(client.get(st["backdrop_overlay_url"]).content)).convert("RGB"))
    mask = np.asarray(Image.open(io.BytesIO(client.get(st["mask_url"]).content))) > 127
    # The objects' silhouette is that of the analytic ray cast, up to its boundary band.
    _, truth = reference_masks(req["camera"], req["scene"]["objects"], 180.0, 45.0)
    changed = (over != backdrop).any(axis=2)
    assert mask.sum() > 50
    assert not (changed & ~mask & ~boundary_band(truth, width=2)).any(), "only shadows and outlines change"
    assert (changed & mask).sum() > 0.9 * mask.sum()
    # Without a backdrop there is no backdrop overlay.
    r2 = client.post("/v1/previews", json={"request": req, "frame_index": 0})
    assert r2.json().get("warnings") == []


@pytest.mark.parametrize("case", ["wrong_size", "mesh", "unknown", "not_an_id"])
def test_bad_backdrop_is_a_422_naming_backdrop(stack, case):
    client, worker, data, tmp = stack
    req = make_request()
    aid = {
        "wrong_size": lambda: upload_asset(client, encode(noise_frame(1, W, H + 2)), "f.png"),
        "mesh": lambda: upload_asset(client, b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "t.obj"),
        "unknown": lambda: "0" * 64,
        "not_an_id": lambda: "../../etc/passwd",
    }[case]()
    r = client.post("/v1/previews", json={"request": req, "frame_index": 0, "backdrop": aid})
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == ["body", "backdrop"]


# --- hostile and failed uploads (issue 26 items 1, 3, 4) -----------------------------------

def padded_png(seed: int, total_bytes: int) -> bytes:
    """A camera-size PNG followed by zeros up to ``total_bytes``: its header reads fine, a zip deflates it ~1000:1."""
    png = encode(noise_frame(seed))
    return png + b"\0" * (total_bytes - len(png))


def deflated_zip(files: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return buf.getvalue()


def canceled_job(client) -> str:
    job_id = client.post("/v1/jobs", json=JOB).json()["id"]
    assert client.delete(f"/v1/jobs/{job_id}").json()["status"] == "canceled"
    return job_id


def job_files(root) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_a_footage_zip_bomb_is_refused_from_the_directory(stack):
    """Frames padded with zeros (the issue's bomb, 24 MiB a frame here): a 422 naming the first, nothing inflated."""
    client, worker, data, tmp = stack
    job_id = canceled_job(client)
    bomb = deflated_zip({f"{i:06d}.png": padded_png(i, 24 << 20) for i in range(3)})
    assert len(bomb) < 200_000
    r = client.post(f"/v1/jobs/{job_id}/footage", files={"frames": ("f.zip", bomb, "application/zip")})
    assert r.status_code == 422, r.text
    err = r.json()["detail"][0]
    assert err["loc"] == ["body", "frames", "000000.png"] and "zip bomb" in err["msg"], err
    root = data / "jobs" / job_id
    assert not (root / "footage").exists() and not list(root.glob(".footage-*"))


def test_footage_over_the_total_cap_is_refused(stack, monkeypatch):
    """Frames each under the ratio cap, together over the total cap (256 MiB; 100 kB here)."""
    import dataclasses

    from shadowgt.footage import uploads as ft

    client, worker, data, tmp = stack
    monkeypatch.setattr(ft, "FOOTAGE_LIMITS", dataclasses.replace(ft.FOOTAGE_LIMITS, max_total_bytes=100_000))
    job_id = canceled_job(client)
    frames = {f"{i:06d}.png": encode(noise_frame(i)) for i in range(3)}  # ~37 kB each, incompressible
    r = client.post(f"/v1/jobs/{job_id}/footage", files={"frames": ("f.zip", deflated_zip(frames), "application/zip")})
    assert r.status_code == 422, r.text
    err = r.json()["detail"][0]
    assert err["loc"] == ["body", "frames", "000002.png"] and "more than 100000 bytes" in err["msg"], err


def test_a_failed_upload_keeps_the_previous_footage_its_overlays_and_its_state(stack, monkeypatch):
    """The disk fills (a fake ENOSPC) while the second frame of a new upload is written."""
    import errno

    from shadowgt import archive
    from shadowgt.queue import JobQueue

    client, worker, data, tmp = stack
    job_id = finished_job(client, worker)
    q = JobQueue(client.app.state.queue.redis)
    frames_bytes = q.bytes_used("")  # the job's own files
    up = zip_of({"000000.png": encode(noise_frame(30)), "000001.png": encode(noise_frame(31))})
    assert client.post(f"/v1/jobs/{job_id}/footage", files={"frames": ("a.zip", up, "application/zip")}).status_code == 202
    before = wait_for(lambda: (lambda s: s if s["status"] == "finished" else None)(
        client.get(f"/v1/jobs/{job_id}/footage").json()), 120, what="the first overlays")
    assert before["overlays_done"] == 2 and before["generation"] == 1
    root = data / "jobs" / job_id
    files = job_files(root)
    assert {"footage/000000.png", "overlays/000001.png", "objects.png"} <= set(files)
    used = q.bytes_used("")
    stored = sum(len(b) for k, b in files.items() if k.startswith(("footage/", "overlays/", "objects.png")))
    assert used == frames_bytes + stored  # footage, overlays and objects count with the job

    real = archive.extract_bounded
    calls = []

    def disk_fills(zf, info, dest, max_bytes):
        calls.append(info.filename)
        if len(calls) == 2:
            with open(dest, "wb") as f:
                f.write(b"half a frame")
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(zf, info, dest, max_bytes)

    monkeypatch.setattr(archive, "extract_bounded", disk_fills)
    new = zip_of({f"{i:06d}.png": encode(noise_frame(40 + i)) for i in range(3)})
    r = client.post(f"/v1/jobs/{job_id}/footage", files={"frames": ("b.zip", new, "application/zip")})
    assert r.status_code == 507, r.text
    assert r.json()["detail"][0]["loc"] == ["data_dir"], r.text
    assert job_files(root) == files, "the previous footage, overlays and objects are untouched"
    assert not list(root.glob(".footage-*")), "no staging left"
    assert client.get(f"/v1/jobs/{job_id}/footage").json() == before
    assert q.bytes_used("") == used
    assert client.get(f"/v1/jobs/{job_id}/frames/1/footage-overlay.png").content == files["overlays/000001.png"]

    # Once there is room again the new upload replaces the old one whole.
    monkeypatch.setattr(archive, "extract_bounded", real)
    r = client.post(f"/v1/jobs/{job_id}/footage", files={"frames": ("b.zip", new, "application/zip")})
    assert r.status_code == 202 and r.json()["generation"] == 2 and r.json()["frames"] == 3, r.text
    st = wait_for(lambda: (lambda s: s if s["status"] == "finished" else None)(
        client.get(f"/v1/jobs/{job_id}/footage").json()), 120, what="the second overlays")
    assert st["overlays_done"] == 3
    now = job_files(root)
    assert sorted(k for k in now if k.startswith(("footage/", "overlays/"))) == \
        [f"footage/{i:06d}.png" for i in range(3)] + [f"overlays/{i:06d}.png" for i in range(3)]
    assert q.bytes_used("") == frames_bytes + sum(
        len(b) for k, b in now.items() if k.startswith(("footage/", "overlays/", "objects.png")))


def test_an_older_overlay_task_stops_once_its_footage_is_replaced(stack, monkeypatch):
    """An upload lands while the previous upload's overlay task is between frames: that task stops,
    removes what it wrote after the switch and leaves the new upload's state alone."""
    from shadowgt.queue import JobQueue
    from shadowgt.settings import get_settings
    from tests.stack import stop_process

    import worker.footage as wf

    client, worker, data, tmp = stack
    w = worker()
    job_id = client.post("/v1/jobs", json=JOB).json()["id"]
    wait_for(lambda: client.get(f"/v1/jobs/{job_id}").json()["status"] == "finished", 120, what="the job")
    stop_process(w)
    q = JobQueue(client.app.state.queue.redis)
    frames_bytes = q.bytes_used("")  # the overlay tasks below wait on the queue; the first runs here, in this process
    first = zip_of({f"{i:06d}.png": encode(noise_frame(50 + i)) for i in range(3)})
    second = zip_of({"000002.png": encode(noise_frame(60))})
    assert client.post(f"/v1/jobs/{job_id}/footage", files={"frames": ("a.zip", first, "application/zip")}
                       ).json()["generation"] == 1
    monkeypatch.setenv("REDIS_URL", client.app.state.settings.redis_url)
    monkeypatch.setenv("SHADOWGT_DATA_DIR", str(data))
    get_settings.cache_clear()
    real, calls = wf.footage_overlay, []

    def upload_lands(*a, **kw):
        calls.append(1)
        if len(calls) == 1:
            r = client.post(f"/v1/jobs/{job_id}/footage", files={"frames": ("b.zip", second, "application/zip")})
            assert r.status_code == 202 and r.json()["generation"] == 2, r.text
        return real(*a, **kw)

    monkeypatch.setattr(wf, "footage_overlay", upload_lands)
    try:
        assert wf.make_overlays(job_id, 1) == {"superseded": True}
        assert len(calls) == 1, "no frame is decoded after the switch"
        root = data / "jobs" / job_id
        assert not list((root / "overlays").glob("*.png")), "the overlay written after the switch is gone"
        st = client.get(f"/v1/jobs/{job_id}/footage").json()
        assert (st["status"], st["generation"], st["frames"], st["overlays_done"]) == ("queued", 2, 1, 0), st
        # A stale task that starts late writes nothing either.
        assert wf.make_overlays(job_id, 1) == {"superseded": True}
        assert client.get(f"/v1/jobs/{job_id}/footage").json() == st
        assert q.bytes_used("") == frames_bytes + (root / "footage" / "000002.png").stat().st_size
    finally:
        get_settings.cache_clear()
    worker()  # the queued tasks: generation 1 skips, generation 2 makes its overlay
    st = wait_for(lambda: (lambda s: s if s["status"] == "finished" else None)(
        client.get(f"/v1/jobs/{job_id}/footage").json()), 120, what="the second overlays")
    assert st["overlays_done"] == 1 and st["generation"] == 2
    assert sorted(p.name for p in (root / "overlays").iterdir()) == ["000002.png"]
