"""Opt-in reuse of frames whose shadows cannot have moved by the tolerance."""

from __future__ import annotations

import numpy as np

from shadowgt.request import JobRequest
from shadowgt.store import FileKind, FrameStore
from tests.conftest import make_request
from shadowgt.mask import read_mask_png
from shadowgt.pipeline import FrameRenderer, FrameStatus
from shadowgt.plan import plan_frames
from shadowgt.region import reuse_keyframes


def test_reuse_keyframes_on_tiny_tracks():
    tips = np.array([[[0.0, 0.0]], [[0.3, 0.0]], [[0.6, 0.0]], [[1.2, 0.0]], [[1.3, 0.0]]])
    assert reuse_keyframes(tips, 1.0).tolist() == [0, 0, 0, 3, 3]
    assert reuse_keyframes(tips, 0.1).tolist() == [0, 1, 2, 3, 4]


def test_reused_masks_stay_within_the_tolerance_of_full_rendering(tmp_path):
    # 10 s steps: the sun moves ~0.04 deg a frame, many masks are identical.
    base = make_request(time={"start": "2012-06-23T16:00:00", "end": "2012-06-23T16:04:50", "step_s": 10},
                        camera={"position_m": [2.0, -3.0, 1.6], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 50,
                                "width_px": 160, "height_px": 120},
                        output={"mask_method": "exact", "images": False})
    full_req = JobRequest.model_validate(base)
    reuse_req = JobRequest.model_validate({**base, "output": {**base["output"], "reuse_tolerance_px": 0.5}})
    plan = plan_frames(full_req)
    full = FrameRenderer(full_req, plan, FrameStore(tmp_path / "full")).render(range(len(plan)))
    reused = FrameRenderer(reuse_req, plan, FrameStore(tmp_path / "reuse")).render(range(len(plan)))
    assert all(r.status is FrameStatus.done for r in full + reused)
    n_reused = sum(r.reused_from is not None for r in reused)
    assert 0 < n_reused < len(plan)
    for r in reused:
        a = read_mask_png(FrameStore(tmp_path / "full").frame_path(FileKind.mask, r.index))
        b = read_mask_png(FrameStore(tmp_path / "reuse").frame_path(FileKind.mask, r.index))
        diff = int((a != b).sum())
        # Half a pixel of movement flips at most the pixels along the shadow's outline.
        assert diff <= 0.05 * max(a.sum(), 1), (r.index, r.reused_from, diff)
    assert FrameStore(tmp_path / "reuse").frames_csv_path.exists() is False  # the renderer writes files, not the table
