"""Rendering a candidate scene's exact cast-shadow masks at the labels' instants, at any resolution.

One candidate is one :class:`~shadowgt.pipeline.FrameRenderer` run over all its
label instants: exact masks only, packed up to 16 suns a POV-Ray frame, so a
candidate with up to 16 labels is one POV-Ray frame (traced only where a cast
shadow can fall). Several candidates render at once, each in its own POV-Ray
processes (:meth:`MaskRenderer.render_many`).
"""

from __future__ import annotations

import tempfile
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

from shadowgt import settings as limits
from shadowgt.errors import RenderError
from shadowgt.request import JobRequest


def masks_only_json(d: dict) -> dict:
    """A request's JSON (a copy) that asks for exact masks alone (the lens kept as it is delivered)."""
    out = dict(d)
    keep = {"distortion": d.get("output", {}).get("distortion", "none")}
    out["output"] = {"mask_method": "exact", "images": False, **keep}
    return out


def scaled_json(d: dict, request: JobRequest, width_px: int, height_px: int) -> dict:
    """A request's JSON seeing the same view at ``width_px`` × ``height_px``: the pinhole as intrinsics,
    scaled per axis (pixels scale; angles do not)."""
    cam = request.camera
    if (width_px, height_px) == (cam.width_px, cam.height_px):
        return d
    sx, sy = width_px / cam.width_px, height_px / cam.height_px
    fx, fy, cx, cy = cam.pinhole_px
    out = dict(d)
    c = dict(d["camera"])
    for k in ("hfov_deg", "sensor_width_mm", "focal_length_mm"):
        c.pop(k, None)
    c.update(width_px=int(width_px), height_px=int(height_px),
             intrinsics={"fx_px": fx * sx, "fy_px": fy * sy, "cx_px": cx * sx, "cy_px": cy * sy})
    out["camera"] = c
    return out


def level_size(width_px: int, height_px: int, scale: float) -> tuple[int, int]:
    """The render size of a resolution level (at least 8 px a side, at most the image limits)."""
    w = max(8, int(round(width_px * scale)))
    h = max(8, int(round(height_px * scale)))
    while w * h > limits.MAX_IMAGE_PIXELS or max(w, h) > limits.MAX_IMAGE_SIDE_PX:
        w, h = max(8, w // 2), max(8, h // 2)
    return w, h


class MaskRenderer:
    """Renders candidates' cast-shadow masks; counts the renders.

    Parameters
    ----------
    runner : shadowgt.povray.PovrayRunner, optional
        The POV-Ray runner (its ``cancel`` event stops a fit's renders).
    parallel : int
        Candidates rendered at once.
    scratch_dir : path, optional
        Where each candidate's masks are written for a moment.
    """

    def __init__(self, runner=None, *, parallel: int = 4, scratch_dir: str | Path | None = None):
        from shadowgt.povray import PovrayRunner

        self.runner = runner or PovrayRunner()
        self.parallel = max(1, int(parallel))
        self.scratch_dir = None if scratch_dir is None else str(scratch_dir)
        self.renders = 0
        self._lock = threading.Lock()

    def render(self, request: JobRequest, times_utc: pd.DatetimeIndex) -> list[np.ndarray]:
        """The exact cast-shadow masks (bool ``(H, W)``) of ``request`` at each instant (UTC, the sun's)."""
        from shadowgt.mask import read_mask_png
        from shadowgt.pipeline import FrameRenderer, FrameStatus
        from shadowgt.plan import plan_at_times
        from shadowgt.store import FileKind, FrameStore

        plan = plan_at_times(request.location, times_utc)
        with tempfile.TemporaryDirectory(prefix="shadowgt-fit-", dir=self.scratch_dir) as work:
            store = FrameStore(work)
            renderer = FrameRenderer(request, plan, store, runner=self.runner, processes=1,
                                     suns_per_frame=16)
            results = renderer.render(range(len(plan)))
            with self._lock:
                self.renders += 1
            failed = [r for r in results if r.status is not FrameStatus.done]
            if failed:
                raise RenderError(f"a fit's render failed: {failed[0].error}")
            return [read_mask_png(store.frame_path(FileKind.mask, i)) for i in range(len(plan))]

    def render_many(self, jobs: list[tuple[JobRequest, pd.DatetimeIndex]]) -> list[list[np.ndarray] | Exception]:
        """Render several candidates at once; each one's masks, or the RenderError it met."""
        def one(job):
            try:
                return self.render(*job)
            except RenderError as e:
                return e

        if len(jobs) <= 1:
            return [one(j) for j in jobs]
        with ThreadPoolExecutor(max_workers=min(self.parallel, len(jobs))) as pool:
            return list(pool.map(one, jobs))
