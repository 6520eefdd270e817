"""The registry is the one list of kinds of truth: a kind named there is rendered and stored for every
frame (daylight, night, reused) and its files are served, with no other change (``shadowgt.truth``)."""

from __future__ import annotations

import numpy as np
from PIL import Image

from shadowgt import truth
from shadowgt.mask import encode_png
from shadowgt.request import JobRequest
from shadowgt.passes import FramePass
from shadowgt.pipeline import FrameRenderer, FrameStatus
from shadowgt.plan import plan_frames
from shadowgt.scene import Pass
from shadowgt.store import FileKind, FrameStore
from shadowgt.truth.base import FrameFile, TruthKind
from tests.conftest import make_request

LIT_FILE = FrameFile("unshadowed", "unshadowed.png", "unshadowed_url")


class Unshadowed(TruthKind):
    """A kind for the test: 255 where no cast shadow falls (the cast-shadow mask inverted)."""

    name = "unshadowed"
    files = (LIT_FILE,)

    @classmethod
    def active(cls, output) -> bool:
        return True

    def frame_passes(self):
        return [FramePass(Pass.mask, crop=True)]

    def finish(self, frame):
        return [(LIT_FILE, encode_png(~frame.cast_shadow))]

    def night(self, index):
        cam = self.job.request.camera
        return [(LIT_FILE, encode_png(np.full((cam.height_px, cam.width_px), 255, np.uint8)))]


def png(path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im).astype(int)


def render(tmp_path, name, time, **output):
    req = JobRequest.model_validate(make_request(
        time=time, camera={"width_px": 64, "height_px": 48},
        output={"mask_method": "exact", "images": False, **output}))
    plan = plan_frames(req)
    store = FrameStore(tmp_path / name)
    results = FrameRenderer(req, plan, store).render(range(len(plan)))
    assert all(r.status is FrameStatus.done for r in results), [r.error for r in results]
    return store, results


def test_a_kind_named_in_the_registry_is_made_for_every_frame_and_served(tmp_path, monkeypatch):
    noon = {"start": "2012-06-23T12:00:00", "end": "2012-06-23T12:08:00", "step_s": 60}
    dusk = {"start": "2012-06-23T20:00:00", "end": "2012-06-23T20:40:00", "step_s": 600, "skip_night": False}
    before = [render(tmp_path, "before-noon", noon, reuse_tolerance_px=2.0), render(tmp_path, "before-dusk", dusk)]
    monkeypatch.setattr(truth, "KINDS", (*truth.KINDS, Unshadowed))
    after = [render(tmp_path, "noon", noon, reuse_tolerance_px=2.0), render(tmp_path, "dusk", dusk)]
    (noon_store, noon_results), (dusk_store, dusk_results) = after
    assert any(r.reused_from is not None for r in noon_results)
    assert any(r.shadow_pixels == 0 for r in dusk_results) and any(r.shadow_pixels > 0 for r in dusk_results)
    for (store, results), (old, _) in zip(after, before):
        for r in results:
            mask = png(store.frame_path(FileKind.mask, r.index))
            # Made from the same passes as the mask, on day, night and reused frames alike.
            assert np.array_equal(png(LIT_FILE.path(store, r.index)), 255 - mask), (store.root.name, r)
            # The kinds already there write what they wrote without it.
            assert store.frame_path(FileKind.mask, r.index).read_bytes() == old.frame_path(FileKind.mask, r.index).read_bytes()
    assert truth.served_file("unshadowed.png") == LIT_FILE
    assert LIT_FILE in truth.frame_files({"images": False})
