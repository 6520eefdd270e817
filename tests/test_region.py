"""The traced region always holds every cast-shadow pixel of the analytic reference."""

from __future__ import annotations

import numpy as np

from shadowgt.request import JobRequest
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


# --- convex casters: their own pixels are left out ------------------------------------------------

def _mixed_objects(rng) -> list[dict]:
    """A tall box beside a cylinder (its shadow climbs the cylinder), a floating sphere, an L-shaped
    prism (it shadows its own inner walls) and a tree (its crown shadows its trunk)."""
    return [
        {"type": "box", "center_m": [0.0, 0.0, 1.0], "size_m": [0.4, 0.4, 2.0], "yaw_deg": float(rng.uniform(0, 90))},
        {"type": "cylinder", "base_m": [float(rng.uniform(0.5, 0.9)), float(rng.uniform(-0.4, 0.4)), 0.0],
         "radius_m": 0.25, "height_m": 1.2},
        {"type": "sphere", "center_m": [-1.0, 0.6, float(rng.uniform(0.4, 1.0))], "radius_m": 0.25},
        {"type": "prism", "footprint_m": [[-1.6, -1.4], [-0.6, -1.4], [-0.6, -1.0], [-1.2, -1.0], [-1.2, -0.2],
                                          [-1.6, -0.2]], "height_m": float(rng.uniform(0.4, 1.2))},
        {"type": "tree", "base_m": [1.2, -1.2, 0.0], "trunk_radius_m": 0.06, "trunk_height_m": 0.8,
         "crown_radius_m": 0.4, "crown_height_m": 0.6},
    ]


def _camera_on_mixed_objects(rng) -> dict:
    """A 96×72 camera south of :func:`_mixed_objects`, looking down at them."""
    return {"position_m": [float(rng.uniform(-4, 4)), float(rng.uniform(-6, -3)), float(rng.uniform(0.5, 6))],
            "look_at_m": [float(rng.uniform(-0.5, 0.5)), float(rng.uniform(-0.5, 0.5)), 0.0],
            "hfov_deg": float(rng.uniform(40, 90)), "width_px": 96, "height_px": 72}


def test_convex_flags_name_the_solids_that_cannot_shadow_themselves():
    from shadowgt.scene import shadow_casters_convex

    rng = np.random.default_rng(1)
    req = JobRequest.model_validate(make_request(scene={"objects": _mixed_objects(rng) + [
        {"type": "cone", "base_m": [2.0, 2.0, 0.0], "radius_m": 0.3, "height_m": 1.0},
        {"type": "prism", "footprint_m": [[3, 0], [4, 0], [4, 1], [3, 1]], "height_m": 1.0},
        {"type": "prism", "footprint_m": [[5, 0], [7, 0], [7, 2], [5, 2]], "height_m": 1.0,
         "holes_m": [[[5.5, 0.5], [6.5, 0.5], [6.5, 1.5], [5.5, 1.5]]]}]}))
    assert shadow_casters_convex(req) == [True, True, True, False, False, True, True, False]


def test_convex_region_contains_every_reference_shadow_pixel():
    from shadowgt.scene import shadow_casters, shadow_casters_convex

    rng = np.random.default_rng(11)
    checked = on_objects = 0
    for _ in range(50):
        cam = _camera_on_mixed_objects(rng)
        objs = _mixed_objects(rng)
        az, el = float(rng.uniform(0, 360)), float(rng.uniform(3, 85))
        req = JobRequest.model_validate(make_request(camera=cam, scene={"objects": objs}))
        sun = sun_vector(az, el)
        region = cast_shadow_region(camera_frame(req.camera), shadow_casters(req), sun, 0.0, shadow_casters_convex(req))
        ref, silhouette = reference_masks(cam, objs, az, el)
        if region is None:
            assert not ref.any()
            continue
        assert not (ref & ~region.mask(72, 96)).any(), (cam, az, el, region)
        checked += int(ref.any())
        on_objects += int((ref & silhouette).sum())
    assert checked > 30 and on_objects > 200, (checked, on_objects)


def test_convex_region_leaves_a_tall_casters_own_pixels_out():
    from shadowgt.scene import shadow_casters, shadow_casters_convex

    objs = [{"type": "cylinder", "base_m": [0.0, 0.0, 0.0], "radius_m": 0.5, "height_m": 6.0}]
    cam = {"position_m": [0.0, -8.0, 9.0], "look_at_m": [0.0, 0.0, 1.0], "hfov_deg": 70, "width_px": 96, "height_px": 72}
    req = JobRequest.model_validate(make_request(camera=cam, scene={"objects": objs}))
    frame, bounds, sun = camera_frame(req.camera), shadow_casters(req), sun_vector(200.0, 50.0)
    whole = cast_shadow_region(frame, bounds, sun, 0.0)
    tight = cast_shadow_region(frame, bounds, sun, 0.0, shadow_casters_convex(req))
    ref, _ = reference_masks(cam, objs, 200.0, 50.0)
    assert ref.any() and not (ref & ~tight.mask(72, 96)).any()
    assert tight.pixels < 0.6 * whole.pixels, (tight, whole)


def test_convex_region_masks_equal_whole_frame_traces(tmp_path):
    """POV-Ray's own masks: tracing only the tight region changes no pixel."""
    from shadowgt.pipeline import FrameRenderer, FrameStatus
    from shadowgt.store import FileKind, FrameStore
    from tests.conftest import known_sun_plan
    from shadowgt.mask import read_mask_png

    rng = np.random.default_rng(5)
    cam = {"position_m": [1.5, -5.0, 3.5], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 70, "width_px": 96, "height_px": 72}
    req = JobRequest.model_validate(make_request(camera=cam, scene={"objects": _mixed_objects(rng)},
                                                 output={"mask_method": "exact", "images": False}))
    suns = [(250.0, 20.0), (200.0, 45.0), (135.0, 30.0), (90.0, 12.0), (300.0, 60.0)]
    plan = known_sun_plan(suns)
    masks = {}
    for name, whole in (("whole", True), ("region", False)):
        store = FrameStore(tmp_path / name)
        res = FrameRenderer(req, plan, store, trace_only_shadow_region=not whole).render(range(len(suns)))
        assert all(r.status is FrameStatus.done for r in res), [r.error for r in res]
        masks[name] = [read_mask_png(store.frame_path(FileKind.mask, i)) for i in range(len(suns))]
    assert sum(int(m.sum()) for m in masks["whole"]) > 1000
    for i, sun in enumerate(suns):
        assert np.array_equal(masks["region"][i], masks["whole"][i]), (sun, int((masks["region"][i] != masks["whole"][i]).sum()))


def test_region_keeps_the_shadows_a_tree_or_a_concave_prism_casts_on_itself():
    from shadowgt.scene import shadow_casters, shadow_casters_convex

    tree = {"type": "tree", "base_m": [0.0, 0.0, 0.0], "trunk_radius_m": 0.1, "trunk_height_m": 1.5,
            "crown_radius_m": 0.6, "crown_height_m": 0.8}
    ell = {"type": "prism", "footprint_m": [[0, 0], [2, 0], [2, 0.5], [0.5, 0.5], [0.5, 2], [0, 2]], "height_m": 2.5}
    checked = 0
    for obj, cam, suns in (
            (tree, {"position_m": [0.0, -5.0, 0.6], "look_at_m": [0.0, 0.0, 1.2], "hfov_deg": 50},
             [(180.0, 65.0), (210.0, 65.0), (150.0, 60.0)]),
            (ell, {"position_m": [4.0, 4.0, 0.8], "look_at_m": [0.5, 0.5, 1.5], "hfov_deg": 60},
             [(90.0, 35.0), (150.0, 20.0), (180.0, 50.0)])):
        cam = dict(cam, width_px=96, height_px=72)
        req = JobRequest.model_validate(make_request(camera=cam, scene={"objects": [obj]}))
        for az, el in suns:
            region = cast_shadow_region(camera_frame(req.camera), shadow_casters(req), sun_vector(az, el), 0.0,
                                        shadow_casters_convex(req))
            ref, silhouette = reference_masks(cam, [obj], az, el)
            assert region is not None and not (ref & ~region.mask(72, 96)).any(), (obj["type"], az, el)
            checked += int((ref & silhouette).sum() > 20)
    assert checked == 6


def test_cover_rectangles_cover_every_pixel_with_fewer():
    from shadowgt.region import cover_rectangles

    rng = np.random.default_rng(3)
    for _ in range(40):
        m = np.zeros((120, 160), bool)
        for _ in range(int(rng.integers(1, 6))):
            r0, c0 = int(rng.integers(0, 110)), int(rng.integers(0, 150))
            m[r0 : r0 + int(rng.integers(1, 30)), c0 : c0 + int(rng.integers(1, 40))] = True
        parts = cover_rectangles(m, max_parts=4, min_saving_px=64)
        cov = np.zeros_like(m)
        for p in parts:
            assert not cov[p.row0 : p.row1 + 1, p.col0 : p.col1 + 1].any()  # no pixel traced twice
            cov[p.row0 : p.row1 + 1, p.col0 : p.col1 + 1] = True
        rows, cols = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
        assert not (m & ~cov).any() and 1 <= len(parts) <= 4
        assert cov.sum() <= (rows[-1] - rows[0] + 1) * (cols[-1] - cols[0] + 1)
    two = np.zeros((100, 100), bool)
    two[:10, :10] = two[-10:, -10:] = True
    assert sum(p.pixels for p in cover_rectangles(two, min_saving_px=64)) == 200


def test_several_windows_trace_the_same_masks_as_one(tmp_path):
    """Two casters far apart: the region is cut into windows, one POV-Ray process each; no pixel changes."""
    from shadowgt.pipeline import FrameRenderer, FrameStatus
    from shadowgt.povray import PovrayRunner
    from shadowgt.store import FileKind, FrameStore
    from tests.conftest import known_sun_plan
    from shadowgt.mask import read_mask_png

    class Counting(PovrayRunner):
        sizes: list = []

        def render_batch(self, text, n, w, h, **kw):
            self.sizes.append((w, h))
            return super().render_batch(text, n, w, h, **kw)

    objs = [{"type": "cylinder", "base_m": [-2.5, 0.0, 0.0], "radius_m": 0.6, "height_m": 2.5},
            {"type": "box", "center_m": [2.5, 0.5, 1.0], "size_m": [1.2, 1.2, 2.0], "yaw_deg": 20.0}]
    cam = {"position_m": [0.0, -6.0, 5.0], "look_at_m": [0.0, 0.5, 0.0], "hfov_deg": 80, "width_px": 256, "height_px": 192}
    req = JobRequest.model_validate(make_request(camera=cam, scene={"objects": objs},
                                                 output={"mask_method": "exact", "images": False}))
    suns = [(175.0 + k, 50.0 - 0.5 * k) for k in range(12)]
    plan = known_sun_plan(suns)
    masks = {}
    for name, kw in (("whole", {"trace_only_shadow_region": False}), ("one", {"max_windows": 1}), ("four", {})):
        runner = Counting()
        runner.sizes = []
        store = FrameStore(tmp_path / name)
        res = FrameRenderer(req, plan, store, runner=runner, processes=1, **kw).render(range(len(suns)))
        assert all(r.status is FrameStatus.done for r in res), [r.error for r in res]
        masks[name] = [read_mask_png(store.frame_path(FileKind.mask, i)) for i in range(len(suns))]
        masks[name + " sizes"] = runner.sizes
    assert len(masks["one sizes"]) == 1 and len(masks["four sizes"]) >= 2, masks["four sizes"]
    assert sum(w * h for w, h in masks["four sizes"]) < 0.7 * sum(w * h for w, h in masks["one sizes"])
    assert all(m.sum() > 50 for m in masks["whole"])
    for i in range(len(suns)):
        assert np.array_equal(masks["one"][i], masks["whole"][i]) and np.array_equal(masks["four"][i], masks["whole"][i])


def test_a_region_under_several_suns_holds_each_one_s():
    """One region for several suns (the penumbra's disc samples at once) holds every reference shadow pixel and
    every box of each sun's own region, convex casters included; below the horizon a sun casts nothing."""
    from shadowgt.scene import shadow_casters, shadow_casters_convex

    rng = np.random.default_rng(23)
    checked = 0
    for _ in range(25):
        cam = _camera_on_mixed_objects(rng)
        objs = _mixed_objects(rng)
        req = JobRequest.model_validate(make_request(camera=cam, scene={"objects": objs}))
        frame, casters, convex = camera_frame(req.camera), shadow_casters(req), shadow_casters_convex(req)
        az, el = float(rng.uniform(0, 360)), float(rng.uniform(15, 70))
        suns = [(az, el), (az + 25.0, el - 10.0), (az - 30.0, el + 12.0), (az, -5.0)]
        boxes = cast_shadow_region(frame, casters, np.array([sun_vector(*s) for s in suns]), 0.0, convex, boxes_only=True)
        cover = np.zeros((72, 96), dtype=bool)
        for r0, r1, c0, c1 in () if boxes is None else boxes:
            cover[r0 : r1 + 1, c0 : c1 + 1] = True
        for s in suns[:3]:
            ref, _ = reference_masks(cam, objs, *s)
            own = cast_shadow_region(frame, casters, sun_vector(*s), 0.0, convex, boxes_only=True)
            for r0, r1, c0, c1 in () if own is None else own:
                assert cover[r0 : r1 + 1, c0 : c1 + 1].all(), (cam, s)
            assert not (ref & ~cover).any(), (cam, s)
            checked += int(ref.any())
    assert checked > 30, checked
    assert cast_shadow_region(frame, casters, np.array([sun_vector(0.0, -5.0)] * 2), 0.0, convex) is None
