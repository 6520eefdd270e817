"""Data-set export: the ISTD layout of archive.zip, and the self (attached) shadow mask beside the cast one."""

from __future__ import annotations

import io
import zipfile

import numpy as np
from PIL import Image

from tests import analytic
from tests.analytic import boundary_band, reference_masks, sun_vector
from tests.conftest import make_request, render_known_suns
from tests.stack import wait_for

JOB = make_request(
    time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:20:00", "step_s": 600},
    camera={"position_m": [2.0, -3.0, 1.6], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 50, "width_px": 64,
            "height_px": 48},
    output={"mask_method": "exact", "images": True, "attached_shadow_mask": True},
)
NAMES = [f"{i:06d}.png" for i in range(3)]


def test_archive_layouts_and_attached_masks(stack):
    client, worker, data, tmp = stack
    job = client.post("/v1/jobs", json=JOB).json()
    no_images = client.post("/v1/jobs", json=make_request(
        time=JOB["time"], camera=JOB["camera"], output={"mask_method": "exact", "images": False})).json()
    worker()
    for j in (job, no_images):
        wait_for(lambda: client.get(j["status_url"]).json()["status"] == "finished", 120, what="the jobs")
    base = job["status_url"]

    # The frame table lists the attached mask; the file is served beside the others.
    frames = client.get(f"{base}/frames").json()
    assert [f["attached_url"] for f in frames] == [f"{base}/frames/{i}/attached.png" for i in range(3)]
    assert client.get(f"{no_images['status_url']}/frames").json()[0]["attached_url"] is None
    r = client.get(frames[0]["attached_url"])
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert client.get(f"{no_images['status_url']}/frames/0/attached.png").status_code == 404

    # Default layout: the contract's folders, plus attached/.
    z = zipfile.ZipFile(io.BytesIO(client.get(f"{base}/archive.zip").content))
    names = set(z.namelist())
    for folder in ("masks", "images", "shadowless", "attached"):
        assert {f"{folder}/{n}" for n in NAMES} <= names
    assert {"frames.csv", "request.json"} <= names
    assert not any(n.startswith("train_") for n in names)
    for n in NAMES:
        cast = np.asarray(Image.open(io.BytesIO(z.read(f"masks/{n}")))) > 127
        attached = np.asarray(Image.open(io.BytesIO(z.read(f"attached/{n}")))) > 127
        assert attached.any() and cast.any() and not (attached & cast).any()

    # ISTD: train_A shadow images, train_B masks, train_C shadow-free images; every frame in each.
    r = client.get(f"{base}/archive.zip", params={"layout": "istd"})
    assert r.status_code == 200 and r.headers["content-type"] == "application/zip"
    assert "istd" in r.headers["content-disposition"]
    zi = zipfile.ZipFile(io.BytesIO(r.content))
    inames = set(zi.namelist())
    folders = {n.split("/")[0] for n in inames if "/" in n}
    assert folders == {"train_A", "train_B", "train_C"}
    for letter, folder in (("A", "images"), ("B", "masks"), ("C", "shadowless")):
        assert sorted(n for n in inames if n.startswith(f"train_{letter}/")) == [f"train_{letter}/{n}" for n in NAMES]
        for n in NAMES:
            assert zi.read(f"train_{letter}/{n}") == z.read(f"{folder}/{n}")
    for n in NAMES:
        a = Image.open(io.BytesIO(zi.read(f"train_A/{n}")))
        b = Image.open(io.BytesIO(zi.read(f"train_B/{n}")))
        c = Image.open(io.BytesIO(zi.read(f"train_C/{n}")))
        assert a.mode == c.mode == "RGB" and b.mode == "L" and a.size == b.size == c.size == (64, 48)
        # Shadow pixels are darker with shadows than without.
        shadow = np.asarray(b) > 127
        la, lc = (np.asarray(im.convert("L"), dtype=int) for im in (a, c))
        assert (la[shadow] < lc[shadow]).all()
    test = zipfile.ZipFile(io.BytesIO(client.get(f"{base}/archive.zip", params={"layout": "istd", "split": "test"}).content))
    assert {n.split("/")[0] for n in test.namelist() if "/" in n} == {"test_A", "test_B", "test_C"}

    # A job without images has no ISTD layout; an unknown layout or split is refused.
    r = client.get(f"{no_images['status_url']}/archive.zip", params={"layout": "istd"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "layout"]
    assert "output.images" in r.json()["detail"][0]["msg"]
    assert client.get(f"{base}/archive.zip", params={"layout": "sbu"}).status_code == 422
    assert client.get(f"{base}/archive.zip", params={"layout": "istd", "split": "val"}).status_code == 422
    # The default layout of the job without images: masks only, as before.
    zn = zipfile.ZipFile(io.BytesIO(client.get(f"{no_images['status_url']}/archive.zip").content))
    assert {n.split("/")[0] for n in zn.namelist() if "/" in n} == {"masks"}


def test_attached_mask_is_the_self_shadow_of_the_analytic_cylinder(tmp_path):
    """Attached = the object's own surface facing away from the sun (never the ground, never a cast shadow)."""
    cyl = {"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 0.3, "height_m": 1.0}
    cam = {"position_m": [2.0, -3.0, 1.6], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 50, "width_px": 128, "height_px": 96}
    req = make_request(camera=cam, scene={"objects": [cyl]},
                       output={"mask_method": "exact", "images": False, "attached_shadow_mask": True})
    suns = [(100.0, 30.0), (300.0, 15.0)]
    masks = render_known_suns(req, suns, tmp_path)
    o, d = analytic.camera_rays(cam["position_m"], cam["look_at_m"], cam["hfov_deg"], 128, 96)
    t = analytic.hit_cylinder(o, d, np.zeros(3), cyl["radius_m"], cyl["height_m"])
    for k, (sun, cast) in enumerate(zip(suns, masks)):
        _, sil = reference_masks(cam, [cyl], *sun)
        normal = analytic._normal(cyl, o + np.where(np.isfinite(t), t, 0.0)[..., None] * d)
        ref = sil & ((normal @ sun_vector(*sun)) < 0)
        attached = np.asarray(Image.open(tmp_path / "attached" / f"{k:06d}.png")) > 127
        assert ref.sum() > 100
        assert not ((attached != ref) & ~boundary_band(ref, sil)).any(), f"sun {sun}"
        assert not (attached & cast).any()


def test_attached_mask_of_a_night_frame_is_empty(tmp_path):
    from shadowgt.request import JobRequest
    from shadowgt.store import FrameStore
    from shadowgt.pipeline import FrameRenderer
    from shadowgt.truth.attached import attached_path
    from shadowgt.plan import plan_frames

    req = JobRequest.model_validate(make_request(
        time={"start": "2012-06-23T23:00:00", "end": "2012-06-23T23:01:00", "step_s": 60},
        output={"mask_method": "exact", "images": False, "attached_shadow_mask": True}))
    store = FrameStore(tmp_path)
    FrameRenderer(req, plan_frames(req), store).render([0, 1])
    for i in (0, 1):
        a = np.asarray(Image.open(attached_path(store, i)))
        assert a.shape == (96, 128) and not a.any()
