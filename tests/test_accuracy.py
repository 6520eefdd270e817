"""Rendered masks against the analytic cast shadow, pixel by pixel."""

from __future__ import annotations

import numpy as np
import pytest

from tests.analytic import assert_exact_mask, reference_masks
from tests.conftest import make_request, render_known_suns

# Low suns (1-3 deg), a near-zenith sun (> 88 deg), azimuths through north, and the rest.
SUNS = [(280.0, 1.0), (100.0, 2.0), (200.0, 3.0), (350.0, 20.0), (0.0, 35.0), (10.0, 50.0),
        (135.0, 60.0), (250.0, 88.5), (45.0, 89.5)]

OBLIQUE = {"position_m": [2.0, -3.0, 1.6], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 50,
           "width_px": 160, "height_px": 120}
STRAIGHT_DOWN = {"position_m": [0.3, 0.2, 6.0], "look_at_m": [0.3, 0.2, 0.0], "hfov_deg": 60,
                 "width_px": 128, "height_px": 128}

CYLINDER = {"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 0.15, "height_m": 1.0, "color": [0.9, 0.8, 0.2]}
BOX = {"type": "box", "center_m": [0.2, 0.1, 0.25], "size_m": [0.5, 0.3, 0.5], "yaw_deg": 30.0,
       "color": [0.3, 0.4, 0.8]}


def assert_matches_reference(mask, camera, objects, sun):
    """The rendered mask is the analytic one but for a few edge ties (tests/analytic.EDGE_TIES)."""
    ref, silhouette = reference_masks(camera, objects, *sun)
    assert_exact_mask(mask, ref, silhouette, f"sun {sun}")
    return ref


@pytest.mark.parametrize("method", ["exact", "difference", "exact+attached"])
@pytest.mark.parametrize("camera", [OBLIQUE, STRAIGHT_DOWN], ids=["oblique", "straight_down"])
@pytest.mark.parametrize("obj", [CYLINDER, BOX], ids=["cylinder", "box"])
def test_mask_matches_analytic_shadow(tmp_path, method, camera, obj):
    # exact+attached: the cast-shadow mask read from the whole exact-mask pass (16 suns a frame), not
    # from the cast shadows alone (48).
    output = {"mask_method": method.split("+")[0], "images": False, "attached_shadow_mask": "+attached" in method}
    req = make_request(camera=camera, scene={"ground": {"color": [0.6, 0.6, 0.6]}, "objects": [obj]}, output=output)
    masks = render_known_suns(req, SUNS, tmp_path)
    for sun, mask in zip(SUNS, masks):
        assert_matches_reference(mask, camera, [obj], sun)


def test_difference_default_threshold_low_sun_dark_ground(tmp_path):
    """Sun 1 deg up, albedo 0.1: the linear 16-bit difference still finds the shadow."""
    req = make_request(camera=OBLIQUE, scene={"ground": {"color": [0.1, 0.1, 0.1]}, "objects": [CYLINDER]},
                       output={"mask_method": "difference", "images": True})
    suns = [(280.0, 1.0), (100.0, 1.0)]
    masks = render_known_suns(req, suns, tmp_path)
    for sun, mask in zip(suns, masks):
        assert mask.sum() > 50
        assert_matches_reference(mask, OBLIQUE, [CYLINDER], sun)
    # The same pair read as 8-bit sRGB images differs by too little for a fixed threshold.
    from PIL import Image
    img = np.asarray(Image.open(tmp_path / "images" / "000000.png"), dtype=int)
    flat = np.asarray(Image.open(tmp_path / "shadowless" / "000000.png"), dtype=int)
    assert ((flat - img).max(axis=-1) > 10).sum() == 0


@pytest.mark.parametrize("scale", [0.01, 1.0, 100.0])
def test_scale_invariance_and_no_speckle(tmp_path, scale):
    """A 5 m tower 30 m away, scaled to 5 cm at 30 cm and to 500 m at 3 km: the same mask."""
    cam = {"position_m": [12.0 * scale, -27.0 * scale, 6.0 * scale], "look_at_m": [0.0, 0.0, 1.5 * scale],
           "hfov_deg": 40, "width_px": 128, "height_px": 96}
    tower = {"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 0.8 * scale, "height_m": 5.0 * scale}
    block = {"type": "box", "center_m": [-3 * scale, 2 * scale, 1.0 * scale], "size_m": [2 * scale, 2 * scale, 2 * scale]}
    req = make_request(camera=cam, scene={"ground": {"color": [0.5, 0.5, 0.5]}, "objects": [tower, block]})
    suns = [(300.0, 8.0), (160.0, 40.0)]
    masks = render_known_suns(req, suns, tmp_path)
    for sun, mask in zip(suns, masks):
        assert_matches_reference(mask, cam, [tower, block], sun)


def test_tall_tower_far_away(tmp_path):
    """A 100 m tower a kilometre from the camera, seen from 250 m up with a 12 deg lens."""
    cam = {"position_m": [300.0, -950.0, 250.0], "look_at_m": [-30.0, 60.0, 20.0], "hfov_deg": 12,
           "width_px": 128, "height_px": 96}
    tower = {"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 6.0, "height_m": 100.0}
    req = make_request(camera=cam, scene={"ground": {"color": [0.5, 0.5, 0.5]}, "objects": [tower]})
    suns = [(250.0, 25.0), (20.0, 30.0)]
    for sun, mask in zip(suns, render_known_suns(req, suns, tmp_path)):
        ref = assert_matches_reference(mask, cam, [tower], sun)
        assert ref.sum() > 80, f"sun {sun}: only {int(ref.sum())} shadow pixels in view: a weak test"


def test_a_sun_lifted_above_the_horizon_by_refraction_lights_the_scene(tmp_path):
    """Querétaro, 23 June 2012 at sunset: the sun's centre is geometrically below the
    horizon but refraction lifts it ~0.3 deg above; lighting uses the apparent elevation
    (CONTRACT), so the 1 m pole casts its ~200 m shadow. Planned by SPA, not given."""
    from shadowgt.mask import read_mask_png
    from shadowgt.request import JobRequest
    from shadowgt.pipeline import FrameRenderer, FrameStatus
    from shadowgt.plan import plan_frames
    from shadowgt.store import FileKind, FrameStore

    cam = {"position_m": [-1.0, -3.0, 1.6], "look_at_m": [3.0, -1.4, 0.0], "hfov_deg": 60,
           "width_px": 128, "height_px": 96}  # looking down the shadow, which runs ESE
    request = make_request(camera=cam, scene={"ground": {"color": [0.6, 0.6, 0.6]}, "objects": [CYLINDER]},
                           time={"start": "2012-06-23T20:21:40", "end": "2012-06-23T20:22:00", "step_s": 20})
    req = JobRequest.model_validate(request)
    plan = plan_frames(req)
    assert len(plan) == 2
    assert (plan.sun_elevation_deg < -0.05).all(), plan.sun_elevation_deg
    assert ((plan.sun_apparent_elevation_deg > 0.2) & (plan.sun_apparent_elevation_deg < 0.35)).all()
    store = FrameStore(tmp_path)
    results = FrameRenderer(req, plan, store).render(range(len(plan)))
    assert [r.status for r in results] == [FrameStatus.done] * 2, [r.error for r in results]
    for i in range(len(plan)):
        mask = read_mask_png(store.frame_path(FileKind.mask, i))
        sun = (float(plan.sun_azimuth_scene_deg[i]), float(plan.sun_apparent_elevation_deg[i]))
        ref = assert_matches_reference(mask, cam, [CYLINDER], sun)
        assert ref.sum() > 300 and results[i].shadow_pixels == ref.sum()
