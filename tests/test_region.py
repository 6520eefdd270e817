"""The traced region always holds every cast-shadow pixel of the analytic reference."""

from __future__ import annotations

import numpy as np

from shadowgt.models import JobRequest
from tests.analytic import reference_masks, sun_vector
from tests.conftest import make_request
from shadowgt.camera import camera_frame
from shadowgt.region import cast_shadow_region
from shadowgt.scene import object_bounds


def test_region_contains_every_reference_shadow_pixel():
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(60):
        cam = {"position_m": [float(rng.uniform(-4, 4)), float(rng.uniform(-6, -2)), float(rng.uniform(0.5, 5))],
               "look_at_m": [float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)), 0.0],
               "hfov_deg": float(rng.uniform(30, 90)), "width_px": 96, "height_px": 72}
        objs = [{"type": "cylinder", "base_m": [0.0, 0.0, 0.0], "radius_m": 0.2, "height_m": float(rng.uniform(0.3, 2))},
                {"type": "box", "center_m": [1.0, 0.5, 0.3], "size_m": [0.4, 0.6, 0.6], "yaw_deg": float(rng.uniform(0, 90))}]
        az, el = float(rng.uniform(0, 360)), float(rng.uniform(1, 89))
        req = JobRequest.model_validate(make_request(camera=cam, scene={"objects": objs}))
        frame = camera_frame(req.camera)
        region = cast_shadow_region(frame, [object_bounds(o) for o in req.scene.objects], sun_vector(az, el), 0.0)
        ref, _ = reference_masks(cam, objs, az, el)
        if region is None:
            assert not ref.any()
            continue
        inside = region.mask(72, 96)
        assert not (ref & ~inside).any(), (cam, az, el, region)
        checked += int(ref.any())
    assert checked > 20


def test_no_visible_shadow_gives_no_region():
    objs = [{"type": "cylinder", "base_m": [0.0, 0.0, 0.0], "radius_m": 0.2, "height_m": 1.0}]
    bounds = [object_bounds(JobRequest.model_validate(make_request(scene={"objects": objs})).scene.objects[0])]
    # Looking east at an empty field from east of the pole; the shadow runs north, behind the camera.
    cam = {"position_m": [5.0, -3.0, 1.5], "look_at_m": [15.0, -3.0, 0.0], "hfov_deg": 30, "width_px": 64, "height_px": 48}
    frame = camera_frame(JobRequest.model_validate(make_request(camera=cam, scene={"objects": objs})).camera)
    assert cast_shadow_region(frame, bounds, sun_vector(180.0, 30.0), 0.0) is None
    # A low western sun throws the shadow east, into that view: now there is a region.
    region = cast_shadow_region(frame, bounds, sun_vector(270.0, 2.0), 0.0)
    ref, _ = reference_masks(cam, objs, 270.0, 2.0)
    assert region is not None and ref.any() and not (ref & ~region.mask(48, 64)).any()
