"""Where in the image a cast shadow can fall, so only that part is traced.

An object's shadow volume is swept from the object along −sun down to the
ground. Projection along a fixed direction onto a plane is affine, so the
volume lies in the convex hull of the object's bounding-box corners and their
ground shadows; seen through a pinhole, a convex set in front of the camera
projects to the hull of its projected points. The union over objects bounds
every pixel that can be in a cast shadow, on the ground or on another object.
Pixels outside it are known to be zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from worker.camera import CameraFrame

_MARGIN_PX = 1
"""Extra pixels around the bound, for rounding at pixel centres."""
_MIN_DEPTH = 1e-9


@dataclass(frozen=True)
class PixelRegion:
    """Rows ``row0..row1`` and columns ``col0..col1``, inclusive, 0-based."""

    row0: int
    row1: int
    col0: int
    col1: int

    @property
    def pixels(self) -> int:
        return (self.row1 - self.row0 + 1) * (self.col1 - self.col0 + 1)

    def union(self, other: "PixelRegion | None") -> "PixelRegion":
        if other is None:
            return self
        return PixelRegion(min(self.row0, other.row0), max(self.row1, other.row1),
                           min(self.col0, other.col0), max(self.col1, other.col1))

    def mask(self, height_px: int, width_px: int) -> np.ndarray:
        m = np.zeros((height_px, width_px), bool)
        m[self.row0 : self.row1 + 1, self.col0 : self.col1 + 1] = True
        return m


def box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The 8 corners of an axis-aligned box, shape ``(8, 3)``."""
    idx = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)])
    return np.where(idx == 1, hi, lo)


def _clip_in_front(camera: CameraFrame, points: np.ndarray) -> np.ndarray | None:
    """Points whose hull is hull(points) ∩ {depth ≥ near}: the front points and
    every crossing of the near plane by a segment between a front and a back point."""
    depth = (points - camera.position) @ camera.forward
    span = float(np.ptp(points, axis=0).max()) + float(np.abs(depth).max())
    near = max(_MIN_DEPTH, 1e-9 * span)
    front, back = points[depth >= near], points[depth < near]
    if len(front) == 0:
        return None
    if len(back) == 0:
        return front
    df = depth[depth >= near][:, None]
    db = depth[depth < near][None, :]
    t = (df - near) / (df - db)  # (F, B): where each front-back segment meets the near plane
    cross = front[:, None, :] + t[..., None] * (back[None, :, :] - front[:, None, :])
    return np.vstack([front, cross.reshape(-1, 3)])


def cast_shadow_region(
    camera: CameraFrame,
    bounds: list[tuple[np.ndarray, np.ndarray]],
    sun_enu: np.ndarray,
    ground_z: float,
) -> PixelRegion | None:
    """The image region that can hold cast shadows under sun ``sun_enu`` (unit ENU, z > 0).

    Parameters
    ----------
    bounds : list of (low, high)
        Each object's axis-aligned ENU bounds, shape ``(3,)`` each.

    Returns
    -------
    PixelRegion or None
        None when no cast shadow can be seen.
    """
    w, h = camera.width_px, camera.height_px
    if sun_enu[2] <= 0:
        return None
    region: PixelRegion | None = None
    for lo, hi in bounds:
        corners = box_corners(np.asarray(lo, float), np.asarray(hi, float))
        drop = np.maximum(corners[:, 2] - ground_z, 0.0) / sun_enu[2]
        shadows = corners - drop[:, None] * sun_enu[None, :]
        hull = _clip_in_front(camera, np.vstack([corners, shadows]))
        if hull is None:
            continue
        col, row, depth = camera.project(hull)
        c0 = int(np.floor(col.min() - 0.5)) - _MARGIN_PX
        c1 = int(np.ceil(col.max() - 0.5)) + _MARGIN_PX
        r0 = int(np.floor(row.min() - 0.5)) - _MARGIN_PX
        r1 = int(np.ceil(row.max() - 0.5)) + _MARGIN_PX
        if c1 < 0 or r1 < 0 or c0 > w - 1 or r0 > h - 1:
            continue
        one = PixelRegion(max(r0, 0), min(r1, h - 1), max(c0, 0), min(c1, w - 1))
        region = one.union(region)
    return region
