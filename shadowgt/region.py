"""Where in the image a cast shadow can fall, so only that part is traced.

An object's shadow volume is swept from the object along −sun down to the
ground. Projection along a fixed direction onto a plane is affine, so the
volume lies in the convex hull of the object's bounding-box corners and their
ground shadows; seen through a pinhole, a convex set in front of the camera
projects to the hull of its projected points. The union over objects bounds
every pixel that can be in a cast shadow, on the ground or on another object.
Pixels outside it are known to be zero.

A *convex* caster (box, cylinder, sphere, cone, a prism or building polygon
that is convex and has no holes) cannot shadow itself, so its own volume need
not be traced: only what receives its shadow, the ground (the hull of its
bounding box's ground shadow) and every other caster's box where it meets the
box around the volume. Seen from above, most of a tall object's pixels then
drop out of the region.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shadowgt.camera import CameraFrame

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


_CORNER_INDEX = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)])


def box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The 8 corners of an axis-aligned box, shape ``(8, 3)``."""
    return np.where(_CORNER_INDEX == 1, hi, lo)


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
    convex: list[bool] | np.ndarray | None = None,
) -> PixelRegion | None:
    """The image region that can hold cast shadows under sun ``sun_enu`` (unit ENU, z > 0).

    Parameters
    ----------
    bounds : list of (low, high)
        Each caster's axis-aligned ENU bounds, shape ``(3,)`` each.
    convex : list of bool, optional
        Whether each caster is convex (it cannot shadow itself; see the module's
        docstring). None: none is, every caster's whole shadow volume is kept.

    Returns
    -------
    PixelRegion or None
        None when no cast shadow can be seen.
    """
    w, h = camera.width_px, camera.height_px
    if sun_enu[2] <= 0 or not bounds:
        return None
    lo = np.array([b[0] for b in bounds], dtype=float)
    hi = np.array([b[1] for b in bounds], dtype=float)
    corners = np.where(_CORNER_INDEX[None] == 1, hi[:, None, :], lo[:, None, :])  # (N, 8, 3)
    drop = np.maximum(corners[..., 2] - ground_z, 0.0) / sun_enu[2]
    hull = np.concatenate([corners, corners - drop[..., None] * sun_enu], axis=1)  # (N, 16, 3)
    if convex is not None and np.any(convex):
        hull = _receiving_sets(hull, lo, hi, np.asarray(convex, dtype=bool), sun_enu, ground_z)
        if hull is None:
            return None
    depth = (hull - camera.position) @ camera.forward
    span = np.ptp(hull, axis=1).max(axis=1) + np.abs(depth).max(axis=1)
    near = np.maximum(_MIN_DEPTH, 1e-9 * span)[:, None]
    in_front = depth >= near
    boxes = []  # (c0, c1, r0, r1) of each object's volume, before clipping to the image
    whole = in_front.all(axis=1)
    if whole.any():
        # Entirely in front of the camera (the usual case): all objects at once.
        col, row, _ = camera.project(hull[whole].reshape(-1, 3))
        col, row = col.reshape(-1, 16), row.reshape(-1, 16)
        boxes.append(np.column_stack([col.min(1), col.max(1), row.min(1), row.max(1)]))
    for k in np.flatnonzero(in_front.any(axis=1) & ~whole):
        clipped = _clip_in_front(camera, hull[k])
        col, row, _ = camera.project(clipped)
        boxes.append(np.array([[col.min(), col.max(), row.min(), row.max()]]))
    if not boxes:
        return None
    b = np.vstack(boxes)
    c0 = np.floor(b[:, 0] - 0.5) - _MARGIN_PX
    c1 = np.ceil(b[:, 1] - 0.5) + _MARGIN_PX
    r0 = np.floor(b[:, 2] - 0.5) - _MARGIN_PX
    r1 = np.ceil(b[:, 3] - 0.5) + _MARGIN_PX
    seen = (c1 >= 0) & (r1 >= 0) & (c0 <= w - 1) & (r0 <= h - 1)
    if not seen.any():
        return None
    return PixelRegion(int(max(r0[seen].min(), 0)), int(min(r1[seen].max(), h - 1)),
                       int(max(c0[seen].min(), 0)), int(min(c1[seen].max(), w - 1)))


def _receiving_sets(hull: np.ndarray, lo: np.ndarray, hi: np.ndarray, convex: np.ndarray, sun_enu: np.ndarray,
                    ground_z: float) -> np.ndarray | None:
    """Point sets, shape ``(M, 16, 3)``, whose projected hulls together bound every cast shadow.

    A non-convex caster keeps its whole volume ``hull[k]``. A convex one gives the
    ground shadow of its box above the ground (a ray from a ground point towards the
    sun meets it only above the ground) and, for every other caster ``j`` whose box
    meets the box around its volume, the intersection of the two boxes: its shadow
    on ``j`` lies in ``j`` and in its volume.
    """
    if len(convex) != len(lo):
        raise ValueError("convex needs one flag a caster")
    sets = [hull[~convex]]
    vol_lo, vol_hi = hull.min(axis=1), hull.max(axis=1)
    for k in np.flatnonzero(convex):
        top = hi[k, 2]
        if top > ground_z:
            above_lo = np.array([lo[k, 0], lo[k, 1], max(lo[k, 2], ground_z)])
            c = box_corners(above_lo, np.array([hi[k, 0], hi[k, 1], top]))
            ground = c - ((c[:, 2] - ground_z) / sun_enu[2])[:, None] * sun_enu
            sets.append(np.concatenate([ground, ground])[None])
        meet_lo = np.maximum(lo, vol_lo[k])
        meet_hi = np.minimum(hi, vol_hi[k])
        meets = np.all(meet_lo <= meet_hi, axis=1)
        meets[k] = False
        for j in np.flatnonzero(meets):
            c = box_corners(meet_lo[j], meet_hi[j])
            sets.append(np.concatenate([c, c])[None])
    sets = [x for x in sets if len(x)]
    return np.concatenate(sets) if sets else None


def shadow_tip_pixels(
    camera: CameraFrame, bounds: list[tuple[np.ndarray, np.ndarray]], sun_enu: np.ndarray, ground_z: float
) -> np.ndarray:
    """Image positions of the ground shadows of every bounding-box corner, shape ``(8·N, 2)``.

    A shadow point's displacement between two suns grows with its caster's
    height above the ground, so the shadows of the corners bound how far any
    shadow edge on the ground moves. Points behind the camera are NaN.
    """
    if not bounds or sun_enu[2] <= 0:
        return np.full((8 * len(bounds), 2), np.nan)
    corners = np.vstack([box_corners(np.asarray(lo, float), np.asarray(hi, float)) for lo, hi in bounds])
    drop = np.maximum(corners[:, 2] - ground_z, 0.0) / sun_enu[2]
    shadows = corners - drop[:, None] * sun_enu[None, :]
    col, row, depth = camera.project(shadows)
    out = np.column_stack([col, row])
    out[depth <= _MIN_DEPTH] = np.nan
    return out


def reuse_keyframes(tips: np.ndarray, tolerance_px: float) -> np.ndarray:
    """For frames in order, the index of the frame each one reuses (itself when rendered).

    ``tips`` has shape ``(F, P, 2)``: frame ``k`` reuses the last rendered frame
    while every tip lies within ``tolerance_px`` of where it was there.
    """
    key = np.arange(len(tips))
    last = None
    for k in range(len(tips)):
        if last is not None:
            d = np.linalg.norm(tips[k] - tips[last], axis=-1)
            if np.all(np.isfinite(d)) and d.size and d.max() < tolerance_px:
                key[k] = last
                continue
        last = k
    return key
