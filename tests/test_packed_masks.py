"""Packed exact-mask passes: several suns in one POV-Ray frame give, sun by sun, the very pass a
frame of its own gives (shadowgt.pipeline.render_mask_passes, shadowgt.mask.unpack_exact_mask_passes);
packed cast shadows alone, three channels of suns, the very cast-shadow mask of that pass
(shadowgt.passes.render_cast_shadows, shadowgt.mask.unpack_cast_shadow_bits)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from shadowgt import settings as cfg
from shadowgt.mask import exact_cast_shadow_mask, unpack_cast_shadow_bits, unpack_exact_mask_passes
from shadowgt.request import JobRequest
from shadowgt.pipeline import FrameRenderer, FrameStatus, render_cast_shadows, render_mask_passes
from shadowgt.povray import PovrayRunner
from shadowgt.store import FrameStore
from tests.conftest import known_sun_plan, make_request

ROOT = Path(__file__).resolve().parent.parent


class CountingRunner(PovrayRunner):
    """Counts the POV-Ray frames asked for."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.frames: list[int] = []

    def render_batch(self, text, n, w, h, **kw):
        self.frames.append(n)
        return super().render_batch(text, n, w, h, **kw)


# Low, grazing and high suns; azimuths 90° and 180° light the block's axis-aligned walls exactly edge-on.
HARD_SUNS = [(90.0, 0.5), (180.0, 0.25), (90.0, 35.0), (180.0, 60.0), (0.0, 20.0), (270.0, 3.0), (45.0, 89.5)]


def urban_request(width_px: int = 128, height_px: int = 96, **output) -> JobRequest:
    req = json.loads((ROOT / "examples" / "urban_block.json").read_text())
    req["camera"].update(width_px=width_px, height_px=height_px)
    req["output"] = {"mask_method": "exact", "images": False, **output}
    return JobRequest.model_validate(req)


def test_packed_passes_equal_a_frame_a_sun_on_the_urban_block(tmp_path):
    """37 objects, 40 suns over the day and the hard ones: 5, 8 and 16 suns a frame change no pixel."""
    rng = np.random.default_rng(3)
    suns = HARD_SUNS + [(float(rng.uniform(60, 300)), float(rng.uniform(1, 75))) for _ in range(33)]
    plan = known_sun_plan(suns)
    req = urban_request()
    runner = CountingRunner()
    fr = FrameRenderer(req, plan, FrameStore(tmp_path), runner=runner)
    cam = fr.render_camera
    one = render_mask_passes(runner, fr.scene, plan.sun_direction_enu, cam.width_px, cam.height_px, suns_per_frame=1)
    assert runner.frames == [40]
    assert sum(int(exact_cast_shadow_mask(p).sum()) > 100 for p in one) > 30
    assert sum(int(((p[..., 2] == 1) & (p[..., 1] == 0)).sum()) > 100 for p in one) > 30  # attached shadows too
    for k, frames in ((5, 8), (8, 5), (16, 3)):
        runner.frames.clear()
        packed = render_mask_passes(runner, fr.scene, plan.sun_direction_enu, cam.width_px, cam.height_px,
                                    suns_per_frame=k)
        assert runner.frames == [frames]
        assert len(packed) == len(suns)
        for j, sun in enumerate(suns):
            assert packed[j].dtype == np.uint8 and packed[j].max() <= 1
            assert np.array_equal(packed[j], one[j]), (k, sun, int((packed[j] != one[j]).sum()))


def test_cast_shadow_frames_equal_a_frame_a_sun_on_the_urban_block(tmp_path):
    """Pass 14: 48 suns at 16 bits (red, green and blue full), 40 and 17 at 16, 24 and 10 at 8 bits: each
    sun's mask is the cast-shadow mask of its own exact-mask pass, pixel for pixel."""
    rng = np.random.default_rng(5)
    suns = HARD_SUNS + [(float(rng.uniform(60, 300)), float(rng.uniform(1, 75))) for _ in range(41)]
    plan = known_sun_plan(suns)
    runner = CountingRunner()
    fr = FrameRenderer(urban_request(), plan, FrameStore(tmp_path), runner=runner)
    cam = fr.render_camera
    args = (runner, fr.scene, plan.sun_direction_enu, cam.width_px, cam.height_px)
    one = [exact_cast_shadow_mask(p) for p in render_mask_passes(*args, suns_per_frame=1)]
    assert sum(int(m.sum()) > 100 for m in one) > 40
    for k, frames in ((48, [1]), (40, [2]), (17, [3]), (24, [2]), (10, [5])):
        runner.frames.clear()
        packed = render_cast_shadows(*args, suns_per_frame=k)
        assert runner.frames == frames, k
        assert len(packed) == len(suns)
        for j, sun in enumerate(suns):
            assert packed[j].dtype == bool
            assert np.array_equal(packed[j], one[j]), (k, sun, int((packed[j] != one[j]).sum()))


def test_packed_caster_passes_equal_a_frame_a_sun(tmp_path):
    """Pass 13 (one instance casting) packs as pass 0 does."""
    objs = [{"type": "box", "center_m": [0.0, 0.0, 1.0], "size_m": [0.4, 0.4, 2.0], "yaw_deg": 25.0},
            {"type": "cylinder", "base_m": [0.7, 0.2, 0.0], "radius_m": 0.25, "height_m": 1.2},
            {"type": "sphere", "center_m": [-1.0, 0.6, 0.7], "radius_m": 0.25}]
    cam = {"position_m": [1.5, -5.0, 3.5], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 70, "width_px": 96, "height_px": 72}
    req = JobRequest.model_validate(make_request(camera=cam, scene={"objects": objs},
                                                 output={"mask_method": "exact", "images": False}))
    suns = [(250.0, 20.0), (200.0, 45.0), (135.0, 30.0), (90.0, 12.0), (300.0, 60.0), (60.0, 8.0), (180.0, 70.0)]
    suns += [(30.0 + 17.0 * j, 5.0 + 4.0 * j) for j in range(13)]
    plan = known_sun_plan(suns)
    fr = FrameRenderer(req, plan, FrameStore(tmp_path))
    for caster in (1, 2):
        args = (fr.runner, fr.scene, plan.sun_direction_enu, 96, 72)
        one = render_mask_passes(*args, caster=caster, suns_per_frame=1)
        packed = render_mask_passes(*args, caster=caster, suns_per_frame=8)
        cast = render_cast_shadows(*args, caster=caster, suns_per_frame=20)  # pass 15: 8 bits, three channels
        assert sum(int(exact_cast_shadow_mask(p).sum()) for p in one) > 200
        for j in range(len(suns)):
            assert np.array_equal(packed[j], one[j]), (caster, suns[j])
            assert np.array_equal(cast[j], exact_cast_shadow_mask(one[j])), (caster, suns[j])


def test_a_job_stores_the_same_files_packed_or_a_frame_a_sun(tmp_path):
    """Masks, attached shadows, deferred images, instances and penumbra: byte for byte."""
    suns = [(200.0, 30.0), (210.0, 28.0), (90.0, 0.5), (140.0, 45.0), (250.0, 12.0), (180.0, 60.0)]
    plan = known_sun_plan(suns)
    req = urban_request(96, 72, images=True, attached_shadow_mask=True, instances=True, penumbra=True,
                        penumbra_samples=9)
    trees = {}
    for name, k in (("one", 1), ("packed", 8)):
        runner = CountingRunner()
        res = FrameRenderer(req, plan, FrameStore(tmp_path / name), runner=runner, suns_per_frame=k,
                            processes=1).render(range(len(suns)))
        assert all(r.status is FrameStatus.done for r in res), [r.error for r in res]
        trees[name] = {p.relative_to(tmp_path / name): p.read_bytes()
                       for p in sorted((tmp_path / name).rglob("*.png"))}
        trees[name + " frames"] = sum(runner.frames)
    assert trees["one"].keys() == trees["packed"].keys()
    kinds = {p.parts[0] for p in trees["one"]}
    assert {"masks", "attached", "penumbra", "images"} <= kinds, kinds
    assert any("instances" in str(p) or "objects" in str(p) for p in trees["one"]), sorted(kinds)
    differ = [str(p) for p in trees["one"] if trees["one"][p] != trees["packed"][p]]
    assert not differ, differ
    # 6 mask suns, 6 × 9 penumbra samples and a caster pass a frame per instance: far fewer frames packed.
    assert trees["packed frames"] < trees["one frames"] / 4, (trees["packed frames"], trees["one frames"])


def test_unpacking_reads_each_bit_as_its_sun():
    red = np.array([[0b1010_0101, 0, 0b1000_0000]], dtype=np.uint8)
    green = np.array([[0b1110_0111, 0b0000_0001, 0b1000_0000]], dtype=np.uint8)
    blue = np.array([[255, 255, 255]], dtype=np.uint8)
    passes = unpack_exact_mask_passes(np.dstack([red, green, blue]), 8)
    assert passes.shape == (8, 1, 3, 3) and passes.dtype == np.uint8
    cast = [exact_cast_shadow_mask(p)[0].tolist() for p in passes]
    assert cast[1] == [True, False, False] and cast[0] == [False, True, False] and cast[6] == [True, False, False]
    assert [p[0, 1, 1] for p in passes] == [1, 0, 0, 0, 0, 0, 0, 0]
    wide = np.zeros((1, 1, 3), dtype=np.uint16)
    wide[0, 0] = [1 << 15, (1 << 15) | 1, 65535]
    p16 = unpack_exact_mask_passes(wide, 16)
    assert exact_cast_shadow_mask(p16[0])[0, 0] and not exact_cast_shadow_mask(p16[15])[0, 0]


def test_cast_shadow_bits_are_read_channel_by_channel():
    """Sun j is bit j mod B of channel j div B (red, green, blue), B the bits of the output."""
    px = np.zeros((1, 4, 3), dtype=np.uint16)
    px[0, 0] = [1 << 15, 0, 0]       # sun 15
    px[0, 1] = [0, 1, 0]             # sun 16
    px[0, 2] = [0, 0, 1 << 7]        # sun 39
    px[0, 3] = [1, 1 << 15, 1 << 9]  # suns 0, 31, 41
    masks = unpack_cast_shadow_bits(px, 42)
    assert masks.shape == (42, 1, 4) and masks.dtype == bool
    assert [np.flatnonzero(masks[:, 0, c]).tolist() for c in range(4)] == [[15], [16], [39], [0, 31, 41]]
    eight = np.array([[[0, 0b1000_0000, 0b10]]], dtype=np.uint8)
    assert np.flatnonzero(unpack_cast_shadow_bits(eight, 18)[:, 0, 0]).tolist() == [15, 17]


@pytest.mark.parametrize("value, count, why", [
    ([0, 0, 0b100], 18, "above"),     # blue's bit 2 is sun 18 at 8 bits: a frame of 18 suns holds 0 to 17
    ([0, 1, 0], 8, "above"),          # green holds no sun in a frame of 8
    ([0, 0, 0], 25, "1 to 24"),
    ([0, 0, 0], 0, "1 to 24"),
])
def test_cast_shadow_unpacking_refuses_bits_of_no_sun(value, count, why):
    with pytest.raises(ValueError, match=why):
        unpack_cast_shadow_bits(np.array([[value]], dtype=np.uint8), count)


def test_a_job_packs_its_cast_shadows_48_suns_a_frame_and_writes_the_same_masks(tmp_path):
    """40 suns, masks alone: one POV-Ray frame of cast shadows a CPU (so the CPUs trace at once), the
    mask files byte for byte those of a frame a sun."""
    rng = np.random.default_rng(11)
    suns = HARD_SUNS + [(float(rng.uniform(60, 300)), float(rng.uniform(1, 75))) for _ in range(33)]
    plan = known_sun_plan(suns)
    req = urban_request(96, 72)
    files, frames = {}, {}
    for name, k in (("one", 1), ("packed", cfg.MASK_SUNS_PER_POVRAY_FRAME)):
        runner = CountingRunner()
        res = FrameRenderer(req, plan, FrameStore(tmp_path / name), runner=runner, suns_per_frame=k,
                            region_as_window=False).render(range(len(suns)))
        assert all(r.status is FrameStatus.done for r in res), [r.error for r in res]
        files[name] = {p.name: p.read_bytes() for p in sorted((tmp_path / name / "masks").glob("*.png"))}
        frames[name] = runner.frames
    assert cfg.MASK_SUNS_PER_POVRAY_FRAME == 48
    cpus = max(1, min(cfg.usable_cpus(), len(suns) // cfg.SPREAD_MIN_SUNS))
    assert sorted(frames["packed"]) == [1] * cpus, frames["packed"]
    assert sum(frames["one"]) == len(suns)
    assert len(files["one"]) == len(suns) and files["one"] == files["packed"]


@pytest.mark.parametrize("red, green, count, why", [
    (0b100, 0b100, 2, "above"),          # a third sun's bit in a frame of two
    (0b01, 0b00, 2, "does not face"),    # lit without facing the sun
    (0, 0, 9, "1 to 8"),
    (0, 0, 0, "1 to 8"),
])
def test_unpacking_refuses_what_no_packed_render_gives(red, green, count, why):
    px = np.array([[[red, green, 255]]], dtype=np.uint8)
    with pytest.raises(ValueError, match=why):
        unpack_exact_mask_passes(px, count)


def test_a_packed_frame_out_of_bounds_fails_the_frame_not_the_worker(tmp_path):
    """A packed render whose values no set of suns gives is POV-Ray output gone wrong: PovrayOutputInvalid."""
    from shadowgt.errors import PovrayOutputInvalid

    class Garbled(PovrayRunner):
        def render_batch(self, text, n, w, h, **kw):
            return [np.full((h, w, 3), 255, dtype=np.uint8) for _ in range(n)]

    req = urban_request(32, 24)
    plan = known_sun_plan([(200.0, 30.0), (210.0, 28.0)])
    fr = FrameRenderer(req, plan, FrameStore(tmp_path))
    with pytest.raises(PovrayOutputInvalid, match="packed"):
        render_mask_passes(Garbled(), fr.scene, plan.sun_direction_enu, 32, 24, suns_per_frame=8)
