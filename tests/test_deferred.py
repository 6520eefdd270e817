"""Deferred shading (shadowgt.shading): images composed from buffers rendered once a sequence
equal a direct POV-Ray render of the same frame (the old two passes a frame, the independent
reference here) within one 8-bit sRGB level on every pixel; requests it cannot reproduce keep
rendering directly."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from shadowgt.models import JobRequest
from shadowgt.pipeline import FrameRenderer, FrameStatus
from shadowgt.povray import PovrayRunner
from shadowgt.mask import linear_to_srgb8
from shadowgt.scene import SKY_COLOR, Pass
from shadowgt.settings import Settings
from shadowgt.shading import GBuffer, ImagesMethod, deferred_unsupported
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
    ({"antialias": True}, "anti-aliased"),
    ({"mask_method": "difference"}, "difference"),
    ({"images": False}, "no images"),
])
def test_what_deferred_shading_cannot_reproduce_renders_directly(tmp_path, output, reason):
    req = scene_request(**output)
    fr = FrameRenderer(JobRequest.model_validate(req), known_sun_plan(SUNS[:1]), FrameStore(tmp_path),
                       images_method="deferred")
    assert fr.images_method is ImagesMethod.direct and reason in fr.images_direct_reason
    assert Pass.albedo not in fr.passes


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
