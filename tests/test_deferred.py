"""Deferred shading (shadowgt.shading): images composed from buffers rendered once a sequence
equal a direct POV-Ray render of the same frame (the old two passes a frame, the independent
reference here) within one 8-bit sRGB level on every pixel; requests it cannot reproduce keep
rendering directly."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from shadowgt.request import JobRequest
from shadowgt.pipeline import FrameRenderer, FrameStatus
from shadowgt.povray import PovrayRunner
from shadowgt.mask import linear_to_srgb8
from shadowgt.scene import SKY_COLOR, Pass, batch_scene_text
from shadowgt.settings import Settings
from shadowgt.shading import GBuffer, ImagesMethod, deferred_unsupported, linear_to_srgb8_fast
from shadowgt.store import FileKind, FrameStore
from tests.conftest import known_sun_plan, make_request

# Every object type, in several colours, one standing in another's shadow, and sky above the horizon.
OBJECTS = [
    {"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 0.15, "height_m": 1.0, "color": [0.9, 0.8, 0.2]},
    {"type": "box", "center_m": [0.7, 0.6, 0.25], "size_m": [0.5, 0.3, 0.5], "yaw_deg": 30.0, "color": [0.3, 0.4, 0.8]},
    {"type": "sphere", "center_m": [-0.8, 0.9, 0.3], "radius_m": 0.3, "color": [0.8, 0.2, 0.2]},
    {"type": "cone", "base_m": [-0.3, 1.8, 0], "radius_m": 0.3, "top_radius_m": 0.05, "height_m": 0.9,
     "color": [0.1, 0.7, 0.6]},
    {"type": "prism", "footprint_m": [[0.9, 1.6], [1.5, 1.7], [1.3, 2.3]], "height_m": 0.6, "color": [0.95, 0.95, 0.9]},
    {"type": "tree", "base_m": [-1.6, 2.6, 0], "trunk_radius_m": 0.06, "trunk_height_m": 0.6, "crown_radius_m": 0.35,
     "crown_height_m": 0.8},
    {"type": "tree", "base_m": [1.8, 3.0, 0], "trunk_radius_m": 0.06, "trunk_height_m": 0.5, "crown_radius_m": 0.3,
     "crown_height_m": 0.9, "crown_shape": "cone"},
]
# Low, grazing, high and near-zenith suns from all sides (azimuth, elevation), degrees.
SUNS = [(30.0, 20.0), (200.0, 4.0), (110.0, 55.0), (300.0, 1.5), (10.0, 88.0)]


def scene_request(**output) -> dict:
    req = make_request(scene={"ground": {"color": [0.5, 0.45, 0.4]}, "objects": OBJECTS},
                       output={"mask_method": "exact", "images": True, **output})
    req["camera"] = {"position_m": [0.3, -3.0, 1.4], "look_at_m": [0.0, 2.0, 0.6], "hfov_deg": 70,
                     "width_px": 160, "height_px": 120}
    return req


class CountingRunner(PovrayRunner):
    """The real POV-Ray, counting what it is asked to render (frames a process)."""

    def __init__(self):
        super().__init__()
        self.frames: list[int] = []

    def render_batch(self, scene_text, frame_count, width_px, height_px, **kw):
        self.frames.append(frame_count)
        return super().render_batch(scene_text, frame_count, width_px, height_px, **kw)


def render(request: dict, out_dir, method: str, suns=SUNS):
    req = JobRequest.model_validate(request)
    store = FrameStore(out_dir)
    runner = CountingRunner()
    fr = FrameRenderer(req, known_sun_plan(suns), store, runner=runner, images_method=method)
    results = fr.render(range(len(suns)))
    assert all(r.status is FrameStatus.done for r in results), [r.error for r in results]
    return fr, store, runner


def png(store: FrameStore, kind: FileKind, i: int) -> np.ndarray:
    with Image.open(store.frame_path(kind, i)) as im:
        return np.asarray(im).astype(int)


def test_deferred_images_equal_direct_renders_within_one_level(tmp_path):
    direct, d_store, d_runner = render(scene_request(), tmp_path / "direct", "direct")
    deferred, f_store, f_runner = render(scene_request(), tmp_path / "deferred", "deferred")
    assert direct.images_method is ImagesMethod.direct
    assert deferred.images_method is ImagesMethod.deferred and deferred.images_direct_reason is None
    # Deferred renders the mask passes (all five suns packed in one POV-Ray frame) plus three buffers
    # once; direct three passes a frame.
    assert sum(f_runner.frames) == 1 + 3
    assert sum(d_runner.frames) == 3 * len(SUNS)
    shadowed = sky = 0
    for i, sun in enumerate(SUNS):
        assert np.array_equal(png(d_store, FileKind.mask, i), png(f_store, FileKind.mask, i))
        for kind in (FileKind.image, FileKind.shadowless):
            a, b = png(d_store, kind, i), png(f_store, kind, i)
            assert a.shape == b.shape == (120, 160, 3)
            worst = int(np.abs(a - b).max())
            assert worst <= 1, f"sun {sun}, {kind.value}: {worst} levels off at {np.argwhere(np.abs(a - b).max(-1) == worst)[:3]}"
        img, free = png(f_store, FileKind.image, i), png(f_store, FileKind.shadowless, i)
        mask = png(f_store, FileKind.mask, i) > 127
        # A cast shadow darkens (barely, on a surface the sun grazes), and nothing else changes.
        assert (img[mask] <= free[mask]).all() and (img[mask].sum(-1) < free[mask].sum(-1)).mean() > 0.9
        assert np.array_equal(img[~mask], free[~mask])
        shadowed += int(mask.sum())
        sky += int((img == linear_to_srgb8(np.array(SKY_COLOR))).all(-1).sum())
    # The comparison covers shadows, attached shadows (grazing suns) and the sky.
    assert shadowed > 2000 and sky > 1000, (shadowed, sky)


def test_sun_moves_the_shading(tmp_path):
    # The buffers are shared, the sun is not: two suns give clearly different shadowless images.
    _, store, _ = render(scene_request(), tmp_path, "deferred", suns=SUNS[:2])
    a, b = png(store, FileKind.shadowless, 0), png(store, FileKind.shadowless, 1)
    assert (np.abs(a - b).max(-1) > 20).mean() > 0.2


def test_distorted_output_composes_on_the_canvas(tmp_path):
    # With output.distortion "apply" the buffers are rendered on the supersampled canvas and the
    # composed image is resampled like a direct one.
    req = scene_request(distortion="apply")
    req["camera"] = {"position_m": [0.3, -3.0, 1.4], "look_at_m": [0.0, 2.0, 0.6],
                     "intrinsics": {"fx_px": 110.0, "fy_px": 112.0, "cx_px": 82.0, "cy_px": 58.0},
                     "distortion": {"k1": -0.25, "k2": 0.05, "p1": 0.001, "p2": 0.0, "k3": 0.0},
                     "width_px": 160, "height_px": 120}
    suns = SUNS[:2]
    _, d_store, _ = render(req, tmp_path / "direct", "direct", suns)
    fr, f_store, _ = render(req, tmp_path / "deferred", "deferred", suns)
    cam, scale = fr.render_camera, fr.canvas_scale
    assert fr.deferred and scale > 1 and fr.gbuffer.shape == (cam.height_px * scale, cam.width_px * scale)
    for i in range(len(suns)):
        for kind in (FileKind.image, FileKind.shadowless):
            assert int(np.abs(png(d_store, kind, i) - png(f_store, kind, i)).max()) <= 1


@pytest.mark.parametrize("output, reason", [
    ({"mask_method": "difference"}, "difference"),
    ({"images": False}, "no images"),
])
def test_what_deferred_shading_cannot_reproduce_renders_directly(tmp_path, output, reason):
    req = scene_request(**output)
    fr = FrameRenderer(JobRequest.model_validate(req), known_sun_plan(SUNS[:1]), FrameStore(tmp_path),
                       images_method="deferred")
    assert fr.images_method is ImagesMethod.direct and reason in fr.images_direct_reason
    assert Pass.albedo not in fr.passes


def test_anti_aliased_images_too_large_to_supersample_render_directly(tmp_path):
    req = scene_request(antialias=True)
    req["camera"].update(width_px=1500, height_px=1000)  # 13.5 M sub-samples a frame
    fr = FrameRenderer(JobRequest.model_validate(req), known_sun_plan(SUNS[:1]), FrameStore(tmp_path),
                       images_method="deferred")
    assert fr.images_method is ImagesMethod.direct and "sub-samples" in fr.images_direct_reason
    req["camera"].update(width_px=1200, height_px=900)
    fr = FrameRenderer(JobRequest.model_validate(req), known_sun_plan(SUNS[:1]), FrameStore(tmp_path),
                       images_method="deferred")
    assert fr.images_method is ImagesMethod.deferred and fr.supersample == 3


def test_unknown_object_types_render_directly():
    req = JobRequest.model_validate(scene_request())
    assert deferred_unsupported(req) is None

    class Mesh:  # a type added later, not checked for deferred shading
        type = "mesh"

    req.scene.objects.append(Mesh())
    assert "mesh" in deferred_unsupported(req)


def test_images_method_setting(monkeypatch, tmp_path):
    assert Settings().images_method == "deferred"
    monkeypatch.setenv("SHADOWGT_IMAGES_METHOD", "direct")
    assert Settings().images_method == "direct"
    monkeypatch.setenv("SHADOWGT_IMAGES_METHOD", "fast")
    with pytest.raises(ValueError, match="SHADOWGT_IMAGES_METHOD"):
        Settings()


def test_compose_refuses_bad_input():
    z = np.zeros((2, 2, 3), np.float32)
    gb = GBuffer.from_passes(z, z, z)
    with pytest.raises(ValueError):
        gb.compose([0.0, 0.0, 0.0], None)
    with pytest.raises(ValueError):
        gb.compose([0.0, float("nan"), 1.0], None)
    with pytest.raises(ValueError):
        gb.compose([0.0, 1.0, 0.0], np.zeros((3, 2), bool))


def test_srgb_table_is_within_one_level_of_the_exact_conversion():
    from shadowgt.shading import linear_to_srgb8_fast

    x = np.linspace(-0.1, 1.1, 2_000_003, dtype=np.float32)
    exact, fast = linear_to_srgb8(x).astype(int), linear_to_srgb8_fast(x).astype(int)
    assert np.abs(exact - fast).max() <= 1 and (exact != fast).mean() < 1e-3


# --- the shadow region rendered as a window of its own size keeps every mask pixel ---------------


def _ray(slots: dict, s: float, t: float) -> np.ndarray:
    v = lambda k: np.array([slots[f"{k}_x"], slots[f"{k}_y"], slots[f"{k}_z"]], float)  # noqa: E731
    return v("dir") + s * v("right") + t * v("up")


def test_window_camera_shoots_the_same_rays():
    from shadowgt.pipeline import window_scene
    from shadowgt.region import PixelRegion
    from shadowgt.scene import prepare_scene

    req = JobRequest.model_validate(scene_request())
    scene = prepare_scene(req)
    w, h = 160, 120
    region = PixelRegion(row0=37, row1=90, col0=11, col1=140)
    win = window_scene(scene, region, w, h)
    rows, cols = region.row1 - region.row0 + 1, region.col1 - region.col0 + 1
    for r_, c_ in [(0, 0), (rows - 1, cols - 1), (5, 77), (rows // 2, 3)]:
        full = _ray(scene.camera_slots, (region.col0 + c_ + 0.5) / w - 0.5, 0.5 - (region.row0 + r_ + 0.5) / h)
        part = _ray(win.camera_slots, (c_ + 0.5) / cols - 0.5, 0.5 - (r_ + 0.5) / rows)
        assert np.allclose(full, part, rtol=0, atol=1e-12), (r_, c_)


def test_window_masks_equal_whole_frame_masks(tmp_path):
    # An off-centre principal point and fx ≠ fy: the window's direction shift is not symmetric.
    req = scene_request()
    req["output"]["images"] = False
    req["camera"] = {"position_m": [0.3, -3.0, 1.4], "look_at_m": [0.0, 2.0, 0.6],
                     "intrinsics": {"fx_px": 100.0, "fy_px": 108.0, "cx_px": 70.0, "cy_px": 66.0},
                     "width_px": 160, "height_px": 120}
    jr = JobRequest.model_validate(req)
    plan = known_sun_plan(SUNS)
    masks = {}
    for name, kw in {"whole": {"trace_only_shadow_region": False},
                     "+SR/+ER": {"region_as_window": False},
                     "window": {}}.items():
        store = FrameStore(tmp_path / name.replace("/", "_"))
        res = FrameRenderer(jr, plan, store, **kw).render(range(len(SUNS)))
        assert all(r.status is FrameStatus.done for r in res)
        masks[name] = [png(store, FileKind.mask, i) for i in range(len(SUNS))]
    assert sum(int((m > 0).sum()) for m in masks["whole"]) > 2000
    for name in ("+SR/+ER", "window"):
        for i in range(len(SUNS)):
            assert np.array_equal(masks[name][i], masks["whole"][i]), (name, SUNS[i])


# --- chunks of one job share the buffers through the job's store --------------------------------


def test_later_chunks_read_the_buffers_instead_of_rendering_them(tmp_path):
    from shadowgt.pipeline import GBUFFER_CACHE_DIR

    req = JobRequest.model_validate(scene_request())
    plan = known_sun_plan(SUNS[:4])
    store = FrameStore(tmp_path)
    first, second = CountingRunner(), CountingRunner()
    FrameRenderer(req, plan, store, runner=first).render([0, 1])
    # The three buffers, a POV-Ray process each, and the two mask passes packed in one frame.
    assert first.frames == [1, 1, 1, 1] and len(list((tmp_path / GBUFFER_CACHE_DIR).glob("*.npy"))) == 1
    FrameRenderer(req, plan, store, runner=second).render([2, 3])
    assert second.frames == [1], second.frames  # the two mask passes only, packed in one frame
    # Same images as a renderer that made its own buffers.
    alone = FrameStore(tmp_path / "alone")
    FrameRenderer(req, plan, alone).render([2, 3])
    for i in (2, 3):
        assert np.array_equal(png(store, FileKind.image, i), png(alone, FileKind.image, i))
    cached, fresh = FrameRenderer(req, plan, store).gbuffer, FrameRenderer(req, plan, FrameStore(tmp_path / "x")).gbuffer
    assert np.array_equal(cached.normal, fresh.normal) and np.array_equal(cached.albedo, fresh.albedo)
    # Another camera is another cache entry; a damaged entry is rendered again, not trusted.
    for f in (tmp_path / GBUFFER_CACHE_DIR).glob("*.npy"):
        f.write_bytes(b"\x93NUMPY garbage")
    third = CountingRunner()
    FrameRenderer(req, plan, store, runner=third).render([1])
    assert third.frames == [1, 1, 1, 1]  # the buffers rendered again, and the mask


# --- real scenes: buildings, a mesh, terrain, textures, clear-sky light ---------------------------

LAT0, LON0 = 20.57, -100.37
PAVILION_OBJ = """# a closed box under a pyramid roof, and an open canopy whose faces point away from the camera
v -1 -1 0
v 1 -1 0
v 1 1 0
v -1 1 0
v -1 -1 1.5
v 1 -1 1.5
v 1 1 1.5
v -1 1 1.5
v 0 0 2.6
v 1.4 -2.6 1.9
v 3.2 -2.6 1.4
v 3.2 -0.8 1.4
v 1.4 -0.8 1.9
f 1 3 2
f 1 4 3
f 1 2 6
f 1 6 5
f 2 3 7
f 2 7 6
f 3 4 8
f 3 8 7
f 4 1 5
f 4 5 8
f 5 6 9
f 6 7 9
f 7 8 9
f 8 5 9
f 10 12 11
f 10 13 12
"""
"""A pavilion: its walls and roof wound outwards; the canopy's two triangles wound so that their normal
points down, away from the camera above it (POV-Ray lights a face seen from behind as seen from the front)."""


def _lonlat(points_en) -> list[list[float]]:
    """East/north metres near (LAT0, LON0) → a closed GeoJSON ring (a local flat-earth conversion: the
    test needs a building here, not its survey-grade place)."""
    m_lat, m_lon = 110574.0, 111320.0 * np.cos(np.radians(LAT0))
    ring = [[LON0 + e / m_lon, LAT0 + n / m_lat] for e, n in points_en]
    return ring + ring[:1]


def campus_like(store, *, lighting="clear_sky", width_px=160, height_px=120, **output) -> dict:
    """Buildings (one with a courtyard, one an L), a mesh from an OBJ file, terrain with a hill under a
    checkered ground texture, trees and a pole, clear-sky light over a June day (five frames, the first
    and last under a low sun)."""
    from shadowgt.assets import parse_asset
    from tests.test_textures import checker, put_image

    data = PAVILION_OBJ.encode()
    mesh_id = store.put(parse_asset(data, "pavilion.obj"), data)[0].id
    courtyard = {"type": "Feature", "properties": {"height": 6.0},
                 "geometry": {"type": "Polygon", "coordinates": [
                     _lonlat([[-6, 4], [6, 4], [6, 16], [-6, 16]]), _lonlat([[-3, 7], [3, 7], [3, 13], [-3, 13]])]}}
    ell = {"type": "Feature", "properties": {"height": 3.5},
           "geometry": {"type": "Polygon", "coordinates": [
               _lonlat([[9, 2], [15, 2], [15, 12], [12, 12], [12, 5], [9, 5]])]}}
    y, x = np.mgrid[0:11, 0:11]
    hill = (1.8 * np.exp(-((x - 4.0) ** 2 + (y - 5.0) ** 2) / 6.0)).round(3)
    hill[0, :] = hill[-1, :] = hill[:, 0] = hill[:, -1] = 0.0
    return {
        "location": {"latitude_deg": LAT0, "longitude_deg": LON0, "elevation_m": 1857,
                     "timezone": "America/Mexico_City"},
        "time": {"start": "2012-06-23T07:30:00", "end": "2012-06-23T19:30:00", "step_s": 10800},
        "camera": {"position_m": [2.0, -20.0, 13.0], "look_at_m": [2.0, 3.0, 2.0], "hfov_deg": 80,
                   "width_px": width_px, "height_px": height_px},
        "scene": {
            "ground": {"texture": {"asset": put_image(store, checker()), "size_m": [8.0, 6.0]},
                       "heightfield": {"origin_m": [-20.0, -14.0], "cell_m": 2.0, "elevations_m": hill.tolist()}},
            "lighting": {"model": lighting},
            "objects": [
                {"type": "buildings", "geojson": {"type": "FeatureCollection", "features": [courtyard, ell]},
                 "color": [0.75, 0.7, 0.62]},
                {"type": "mesh", "asset": mesh_id, "position_m": [-6.0, -5.0, 0.0], "yaw_deg": 30.0, "scale": 1.5,
                 "color": [0.8, 0.35, 0.25]},
                {"type": "tree", "base_m": [4.0, -6.0, 0.0], "trunk_radius_m": 0.2, "trunk_height_m": 2.0,
                 "crown_radius_m": 1.5, "crown_height_m": 2.5},
                {"type": "cylinder", "base_m": [-1.0, -9.0, 0.0], "radius_m": 0.08, "height_m": 4.0,
                 "color": [0.3, 0.3, 0.3]},
            ],
        },
        "output": {"mask_method": "exact", "images": True, **output},
    }


def render_plan(request: dict, out_dir, method: str):
    from shadowgt.plan import plan_frames

    req = JobRequest.model_validate(request)
    plan = plan_frames(req)
    store = FrameStore(out_dir)
    runner = CountingRunner()
    fr = FrameRenderer(req, plan, store, runner=runner, images_method=method)
    results = fr.render(range(len(plan)))
    assert all(r.status is FrameStatus.done for r in results), [r.error for r in results]
    return fr, store, runner, plan


def test_real_scene_deferred_images_equal_direct_renders(tmp_path, asset_store):
    # Everything a campus has, lit by the clear sky: deferred shading is used, and equals the direct passes.
    req = campus_like(asset_store)
    direct, d_store, _, plan = render_plan(req, tmp_path / "direct", "direct")
    deferred, f_store, f_runner, _ = render_plan(req, tmp_path / "deferred", "deferred")
    assert deferred.images_method is ImagesMethod.deferred, deferred.images_direct_reason
    assert sum(f_runner.frames) == 1 + 3  # five suns packed in one mask frame, the three buffers once
    sun_i, sky_a = deferred.job.lighting
    assert len(plan) == 5 and plan.sun_up.all() and np.ptp(sun_i / sky_a) > 1.0  # the light changes by day
    shadowed = sky = 0
    for i in range(len(plan)):
        assert np.array_equal(png(d_store, FileKind.mask, i), png(f_store, FileKind.mask, i))
        for kind in (FileKind.image, FileKind.shadowless):
            a, b = png(d_store, kind, i), png(f_store, kind, i)
            worst = int(np.abs(a - b).max())
            assert worst <= 1, f"frame {i}, {kind.value}: {worst} levels off at {np.argwhere(np.abs(a - b).max(-1) == worst)[:3]}"
        shadowed += int((png(f_store, FileKind.mask, i) > 127).sum())
        sky += int((png(f_store, FileKind.image, i) == linear_to_srgb8(np.array(SKY_COLOR))).all(-1).sum())
    assert shadowed > 3000 and sky > 1000, (shadowed, sky)


@pytest.mark.parametrize("part", ["buildings", "mesh", "terrain"])
def test_real_scene_parts_are_deferred(asset_store, part):
    req = campus_like(asset_store, lighting="default")
    keep = {"buildings": ["buildings"], "mesh": ["mesh"], "terrain": []}[part]
    req["scene"]["objects"] = [o for o in req["scene"]["objects"] if o["type"] in keep]
    if part != "terrain":
        del req["scene"]["ground"]["heightfield"]
    assert deferred_unsupported(JobRequest.model_validate(req)) is None


# --- anti-aliased images: a supersampled G-buffer and mask pass, box-filtered ----------------------


def supersampled_reference(fr, k: int = 3) -> dict[tuple[FileKind, int], np.ndarray]:
    """The independent reference of anti-aliased images: POV-Ray's image and shadowless passes rendered
    ``k`` times finer a side, one ray a sub-sample (no adaptive anti-aliasing: ``+A`` is not a box filter),
    each ``k × k`` averaged in linear light; resampled into a distorted frame like any image; 8-bit sRGB."""
    job = fr.job
    w, h = job.canvas_size
    sun = job.plan.sun_direction_enu
    n = len(sun)
    sun_i, sky_a = job.lighting
    text = batch_scene_text(job.scene, np.concatenate([sun, sun]), [Pass.image] * n + [Pass.shadowless] * n,
                            sun_intensities=np.concatenate([sun_i, sun_i]), sky_ambients=np.concatenate([sky_a, sky_a]))
    renders = job.runner.render_batch(text, 2 * n, w * k, h * k, bits=16, extra_files=job.scene.files)
    out = {}
    for j, r in enumerate(renders):
        img = r.reshape(h, k, w, k, 3).mean(axis=(1, 3))
        if job.warp is not None:
            img = job.warp.image(img)
        out[(FileKind.image if j < n else FileKind.shadowless, j % n)] = linear_to_srgb8(img).astype(int)
    return out


def assert_antialiased(fr, store: FrameStore, aliased: FrameStore, frames: int, *, min_fixed: int) -> None:
    """Anti-aliased images within one level of the supersampled reference on every pixel, masks byte for byte
    those of the aliased render, and the aliased images far from the reference at ``min_fixed`` pixels."""
    assert fr.images_method is ImagesMethod.deferred and fr.supersample == 3, fr.images_direct_reason
    fixed = 0
    for (kind, i), ref in supersampled_reference(fr).items():
        assert store.frame_path(FileKind.mask, i).read_bytes() == aliased.frame_path(FileKind.mask, i).read_bytes()
        got = png(store, kind, i)
        worst = int(np.abs(got - ref).max())
        assert worst <= 1, f"frame {i}, {kind.value}: {worst} levels off at {np.argwhere(np.abs(got - ref).max(-1) == worst)[:3]}"
        fixed += int((np.abs(png(aliased, kind, i) - ref).max(-1) > 1).sum())
    assert fixed > min_fixed, fixed  # edges, shadow edges: what anti-aliasing is for


def test_antialiased_images_equal_a_supersampled_direct_render(tmp_path):
    fr, store, runner = render(scene_request(antialias=True), tmp_path / "aa", "deferred")
    _, aliased, _ = render(scene_request(), tmp_path / "aliased", "deferred")
    # One packed frame of the five suns' mask passes (3× finer), the three buffers once (a process each).
    assert sorted(runner.frames) == [1, 1, 1, 1]
    assert fr.gbuffer.shape == (360, 480) and fr.gbuffer.image_shape == (120, 160)
    assert_antialiased(fr, store, aliased, len(SUNS), min_fixed=2000)


def test_antialiased_real_scene_equals_a_supersampled_direct_render(tmp_path, asset_store):
    fr, store, _, plan = render_plan(campus_like(asset_store, antialias=True), tmp_path / "aa", "deferred")
    _, aliased, _, _ = render_plan(campus_like(asset_store), tmp_path / "aliased", "deferred")
    assert_antialiased(fr, store, aliased, len(plan), min_fixed=10000)


def test_antialiased_distorted_images_compose_on_the_supersampled_canvas(tmp_path):
    req = scene_request(distortion="apply", antialias=True)
    req["camera"] = {"position_m": [0.3, -3.0, 1.4], "look_at_m": [0.0, 2.0, 0.6],
                     "intrinsics": {"fx_px": 66.0, "fy_px": 67.0, "cx_px": 49.0, "cy_px": 35.0},
                     "distortion": {"k1": -0.25, "k2": 0.05, "p1": 0.001, "p2": 0.0, "k3": 0.0},
                     "width_px": 96, "height_px": 72}
    fr, store, _ = render(req, tmp_path / "aa", "deferred", SUNS[:2])
    req["output"]["antialias"] = False
    _, aliased, _ = render(req, tmp_path / "aliased", "deferred", SUNS[:2])
    w, h = fr.job.canvas_size
    assert fr.canvas_scale == 2 and fr.gbuffer.shape == (3 * h, 3 * w)
    assert_antialiased(fr, store, aliased, 2, min_fixed=300)


def _sphere_buffers(k: int, rows: int = 24, cols: int = 32):
    """Synthetic supersampled buffers: a sphere's curved normals over a ground plane, a textured
    albedo, sky in a corner, rendered ``k`` times finer a side (the passes' max(0, ±n) form)."""
    y, x = np.mgrid[0 : rows * k, 0 : cols * k] + 0.5
    y, x = y / k, x / k
    d2 = ((x - 14.0) ** 2 + (y - 11.0) ** 2) / 81.0
    normal = np.zeros((rows * k, cols * k, 3))
    normal[..., 1] = 1.0
    inside = d2 < 1.0
    normal[inside] = np.stack([(x - 14.0) / 9.0, np.sqrt(np.clip(1 - d2, 0, 1)), -(y - 11.0) / 9.0], -1)[inside]
    sky = (x > 26) & (y < 6)
    normal[sky] = 0.0
    rng = np.random.default_rng(7)
    albedo = np.where(sky[..., None], 0.0, 0.2 + 0.7 * rng.random((rows * k, cols * k, 3)))
    f = np.float32
    return GBuffer.from_passes(np.maximum(normal, 0).astype(f), np.maximum(-normal, 0).astype(f), albedo.astype(f),
                               supersample=k)


def test_supersampled_composition_is_the_box_filter_of_the_sub_samples():
    # The sums that compose most pixels at image resolution (shadowgt.shading._PixelBlocks) against the plain
    # way: every sub-sample composed, then each pixel's k × k averaged. A terminator crosses the sphere, a
    # cast shadow's edge crosses pixels at odd places.
    k = 3
    gb = _sphere_buffers(k)
    sun = np.array([0.8, 0.35, 0.3])
    rows, cols = gb.shape
    y, x = np.mgrid[0:rows, 0:cols]
    cast = ((y + 0.4 * x) % 17 < 7) & gb.hit
    s = (sun / np.linalg.norm(sun)).astype(np.float32)
    for mask in (None, cast):
        light = np.maximum(gb.normal @ s, 0.0) * 0.7
        if mask is not None:
            light[mask] = 0.0
        sub = gb.albedo * (light + 0.3)[..., None]
        sub[~gb.hit] = SKY_COLOR
        want = sub.reshape(rows // k, k, cols // k, k, 3).mean(axis=(1, 3))
        got = gb.compose(sun, mask, sun_intensity=0.7, sky_ambient=0.3)
        assert got.shape == (rows // k, cols // k, 3)
        assert np.abs(got - want).max() < 2e-6
    img, free = gb.compose_srgb8(sun, cast, sun_intensity=0.7, sky_ambient=0.3)
    assert np.array_equal(free, linear_to_srgb8_fast(gb.compose(sun, None, sun_intensity=0.7, sky_ambient=0.3)))
    assert np.array_equal(img, linear_to_srgb8_fast(gb.compose(sun, cast, sun_intensity=0.7, sky_ambient=0.3)))
    # Terminator pixels and partly shadowed ones are there.
    facing = (gb.normal @ s > 0).reshape(rows // k, k, cols // k, k).mean(axis=(1, 3))
    part = cast.reshape(rows // k, k, cols // k, k).mean(axis=(1, 3))
    assert ((facing > 0) & (facing < 1)).sum() > 10 and ((part > 0) & (part < 1)).sum() > 50


def test_supersample_must_be_odd_and_fit():
    z = np.zeros((6, 6, 3), np.float32)
    for bad in (2, 4, 0):
        with pytest.raises(ValueError, match="supersample"):
            GBuffer.from_passes(z, z, z, supersample=bad)
    with pytest.raises(ValueError, match="supersample"):
        GBuffer.from_passes(z[:5], z[:5], z[:5], supersample=3)
    gb = GBuffer.from_passes(z, z, z, supersample=3)
    with pytest.raises(ValueError):
        gb.compose([0.0, 1.0, 0.0], np.zeros((2, 2), bool))  # the mask is at the sub-samples
