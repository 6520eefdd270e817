"""A small scene for the fit's tests (96 × 72): two buildings, a pole, a kiosk; labels rendered from a
perturbed copy of it, so that a fit has a known answer to recover."""

from __future__ import annotations

import copy

import numpy as np
import pandas as pd

from shadowgt.fit.parameters import ParameterSpace
from shadowgt.fit.render import MaskRenderer
from shadowgt.request import JobRequest
from shadowgt.plan import plan_frames

W, H = 96, 72
SCENE = {
    "location": {"latitude_deg": 20.57, "longitude_deg": -100.37, "elevation_m": 1857,
                 "timezone": "America/Mexico_City"},
    "time": {"start": "2012-06-23T16:00:00", "end": "2012-06-23T19:00:00", "step_s": 3600},
    "camera": {"position_m": [-1.0, -14.0, 14.0], "rotation_deg": {"yaw": 12.0, "pitch": -40.0}, "hfov_deg": 75,
               "width_px": W, "height_px": H},
    "scene": {"objects": [
        {"type": "prism", "footprint_m": [[-12, 8], [-4, 8], [-4, 16], [-12, 16]], "height_m": 9.0},
        {"type": "prism", "footprint_m": [[5, 14], [13, 14], [13, 20], [5, 20]], "height_m": 6.0},
        {"type": "cylinder", "base_m": [0, 2, 0], "radius_m": 0.3, "height_m": 4.0},
        {"type": "box", "center_m": [-4, -3, 1.25], "size_m": [3.0, 1.5, 2.5], "yaw_deg": 15}]},
    "output": {"mask_method": "exact", "images": False},
}
"""Four frames, 16:00 to 19:00 local, an hour apart (the sun from 58° down to 18°)."""


def scene(**camera) -> dict:
    d = copy.deepcopy(SCENE)
    d["camera"].update(camera)
    return d


def frame_times(request: dict) -> pd.DatetimeIndex:
    return plan_frames(JobRequest.model_validate(request)).times_utc


def render_at(request: dict, truth: dict, times_utc: pd.DatetimeIndex | None = None) -> list[np.ndarray]:
    """The masks of ``request`` with the free parameters at ``truth`` (path → value; the clock too),
    at the request's planned frames (camera clock), as a fit would render them."""
    req = JobRequest.model_validate(request)
    times = frame_times(request) if times_utc is None else times_utc
    bounds = {}
    for k, v in truth.items():
        n = nominal_of(req, k)
        d = 0.05 * max(abs(n), abs(v), 1e-3)
        bounds[k] = [min(v, n) - d, max(v, n) + d]
    space = ParameterSpace(req, bounds)
    values = [truth[p.name] for p in space.params]
    cand = space.request_at(values)
    return MaskRenderer(parallel=4).render(cand, times + pd.Timedelta(seconds=space.clock_offset_s(values)))


def nominal_of(req: JobRequest, path: str) -> float:
    from shadowgt.fit.parameters import base_json, nominal_value

    return nominal_value(base_json(req, [path])[0], path)


def polygons_of(mask: np.ndarray) -> list[list[float]]:
    """COCO polygons whose rasterisation (a pixel is in when its centre is) is ``mask`` again: the outer
    boundaries traced on the mask at twice its size, a quarter pixel inside the pixels' edges."""
    import cv2

    big = np.kron(mask.astype(np.uint8), np.ones((2, 2), np.uint8))
    contours, _ = cv2.findContours(big, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    return [((c.reshape(-1, 2) + 0.5) / 2.0).ravel().tolist() for c in contours if len(c) >= 3]


def labels_of(request: dict, masks: list[np.ndarray]) -> list[dict]:
    """Labels at the request's planned frames (ISO times with offsets, as the camera's clock shows them)."""
    times = plan_frames(JobRequest.model_validate(request)).times_local
    return [{"time": t.isoformat(), "mask": m} for t, m in zip(times, masks)]
