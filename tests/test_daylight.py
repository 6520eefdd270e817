"""Clear-sky daylight: pvlib's Ineichen irradiance at each frame, and images lit by it (real POV-Ray)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pvlib
import pytest
from PIL import Image

import shadowgt
from shadowgt.request import JobRequest
from shadowgt.plan import plan_frames
from tests.analytic import reference_masks
from tests.conftest import make_request

DAY = {"start": "2012-06-23T07:00:00", "end": "2012-06-23T19:00:00", "step_s": 3600}
# Straight down on flat white ground beside a mast: lit ground and cast shadow in every frame.
CAMERA = {"position_m": [0.0, 0.0, 12.0], "look_at_m": [0.0, 0.0, 0.0], "up_m": [0.0, 1.0, 0.0], "hfov_deg": 60,
          "width_px": 96, "height_px": 96}
MAST = {"type": "cylinder", "base_m": [0.0, 0.0, 0.0], "radius_m": 0.6, "height_m": 3.0, "color": [0.5, 0.5, 0.5]}


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    c = v / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


@pytest.mark.parametrize("turbidity", [None, 2.5])
def test_irradiance_equals_pvlib_s_ineichen(turbidity):
    req = JobRequest.model_validate(make_request(time=DAY, scene={"lighting": {"model": "clear_sky",
                                                                               "linke_turbidity": turbidity}}))
    plan = plan_frames(req)
    loc = req.location
    site = pvlib.location.Location(loc.latitude_deg, loc.longitude_deg, altitude=loc.elevation_m)
    solpos = pd.DataFrame({"apparent_zenith": 90.0 - plan.sun_apparent_elevation_deg,
                           "zenith": 90.0 - plan.sun_elevation_deg,
                           "apparent_elevation": plan.sun_apparent_elevation_deg}, index=plan.times_utc)
    kw = {} if turbidity is None else {"linke_turbidity": turbidity}
    want = site.get_clearsky(plan.times_utc, model="ineichen", solar_position=solpos, **kw).fillna(0.0)
    got = plan.irradiance
    for ours, theirs in (("dni_w_m2", "dni"), ("dhi_w_m2", "dhi"), ("ghi_w_m2", "ghi")):
        np.testing.assert_allclose(got[ours].to_numpy(), want[theirs].to_numpy(), rtol=1e-9, atol=1e-9)
    assert got["dni_w_m2"].max() > 500 and got["dni_w_m2"].iloc[0] < got["dni_w_m2"].iloc[5]
    table = shadowgt.sun_table(req)
    assert {"dni_w_m2", "dhi_w_m2", "ghi_w_m2"} <= set(table.columns)
    assert table["ghi_w_m2"].iloc[5] == pytest.approx(float(want["ghi"].iloc[5]), abs=1e-3)


def test_the_images_lit_shadowed_ratio_follows_dni_and_dhi(tmp_path):
    req = make_request(time=DAY, camera=CAMERA,
                       scene={"ground": {"color": [1.0, 1.0, 1.0]}, "objects": [MAST],
                              "lighting": {"model": "clear_sky"}},
                       output={"mask_method": "exact", "images": True})
    result = shadowgt.render(req, tmp_path / "sky")
    frames = result.frames
    up = frames["sun_apparent_elevation_deg"] > 0
    assert up.sum() >= 10
    checked = 0
    for i, row in frames[up].iterrows():
        img = srgb_to_linear(np.asarray(Image.open(tmp_path / "sky" / "images" / f"{i:06d}.png"), float))[..., 0]
        mask = np.asarray(Image.open(result.mask_path(i))) > 127
        # Ground pixels: not the mast's silhouette, away from the shadow's edges.
        _, mast = reference_masks(CAMERA, [MAST], row["sun_azimuth_scene_deg"], row["sun_apparent_elevation_deg"])
        from scipy.ndimage import binary_erosion

        shadow = binary_erosion(mask & ~mast, iterations=2)
        lit = binary_erosion(~mask & ~mast, iterations=2)
        if shadow.sum() < 10:
            continue
        ratio = img[lit].mean() / img[shadow].mean()
        h = math.radians(row["sun_apparent_elevation_deg"])
        want = (row["dni_w_m2"] * math.sin(h) + row["dhi_w_m2"]) / row["dhi_w_m2"]
        assert ratio == pytest.approx(want, rel=0.02), (i, ratio, want)
        checked += 1
    assert checked >= 8
    # One exposure: noon is brighter than the morning in the images, as in the sky.
    assert frames.loc[5, "ghi_w_m2"] > frames.loc[0, "ghi_w_m2"]


def test_masks_never_depend_on_lighting(tmp_path):
    base = dict(time={"start": "2012-06-23T08:00:00", "end": "2012-06-23T16:00:00", "step_s": 14400}, camera=CAMERA,
                output={"mask_method": "exact", "images": True})
    a = shadowgt.render(make_request(**base, scene={"objects": [MAST]}), tmp_path / "a")
    b = shadowgt.render(make_request(**base, scene={"objects": [MAST], "lighting": {"model": "clear_sky"}}),
                        tmp_path / "b")
    for i in a.frames.index:
        assert (np.asarray(Image.open(a.mask_path(i))) == np.asarray(Image.open(b.mask_path(i)))).all()
    # The images do differ: the default sun is 0.8 at every frame.
    assert (np.asarray(Image.open(tmp_path / "a" / "images" / "000000.png")) !=
            np.asarray(Image.open(tmp_path / "b" / "images" / "000000.png"))).any()


def test_lighting_is_validated():
    with pytest.raises(ValueError, match="linke_turbidity"):
        JobRequest.model_validate(make_request(scene={"lighting": {"model": "clear_sky", "linke_turbidity": -1}}))
    with pytest.raises(ValueError, match="model"):
        JobRequest.model_validate(make_request(scene={"lighting": {"model": "overcast"}}))


def test_the_service_s_frame_table_uses_the_request_s_turbidity(stack):
    """``GET /v1/jobs/{id}/frames`` plans pages from the stored instants: with ``linke_turbidity`` set, its
    irradiance is pvlib's for that turbidity, not the monthly climatology's (no worker needed)."""
    client, worker, data, tmp = stack
    body = make_request(time=DAY, scene={"lighting": {"model": "clear_sky", "linke_turbidity": 2.0}},
                        camera={"width_px": 32, "height_px": 24})
    job = client.post("/v1/jobs", json=body)
    assert job.status_code == 202, job.text
    rows = client.get(job.json()["status_url"] + "/frames", params={"offset": 0, "limit": 20}).json()
    req = JobRequest.model_validate(body)
    want = plan_frames(req).irradiance
    climatology = plan_frames(JobRequest.model_validate(make_request(time=DAY))).irradiance
    got = np.array([r["dni_w_m2"] for r in rows])
    np.testing.assert_allclose(got, want["dni_w_m2"].to_numpy(), rtol=0, atol=5.1e-4)  # served to 3 decimals
    assert np.abs(got - climatology["dni_w_m2"].to_numpy()).max() > 5.0
