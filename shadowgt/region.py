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

    @classmethod
    def bounding(cls, parts: np.ndarray) -> "PixelRegion":
        """The box around ``parts``, shape ``(M, 4)``: rows ``row0, row1, col0, col1`` of each (inclusive)."""
        return cls(int(parts[:, 0].min()), int(parts[:, 1].max()), int(parts[:, 2].min()), int(parts[:, 3].max()))

    def scaled(self, scale: int) -> "PixelRegion":
        """The same pixels on a canvas ``scale`` times finer a side (each pixel becomes ``scale × scale``)."""
        if scale == 1:
            return self
        return PixelRegion(self.row0 * scale, (self.row1 + 1) * scale - 1,
                           self.col0 * scale, (self.col1 + 1) * scale - 1)

    def union(self, other: "PixelRegion | None") -> "PixelRegion":
        if other is None:
            return self
        return PixelRegion(min(self.row0, other.row0), max(self.row1, other.row1),
                           min(self.col0, other.col0), max(self.col1, other.col1))

    def meets(self, other: "PixelRegion") -> bool:
        """Whether the two share a pixel."""
        return (self.row0 <= other.row1 and other.row0 <= self.row1
                and self.col0 <= other.col1 and other.col0 <= self.col1)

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
    *,
    boxes_only: bool = False,
) -> PixelRegion | np.ndarray | None:
    """The image region that can hold cast shadows under sun ``sun_enu`` (unit ENU, z > 0), or under any of
    several suns (shape ``(S, 3)``: a region that holds each one's, e.g. a solar disc's samples at once).

    Parameters
    ----------
    bounds : list of (low, high)
        Each caster's axis-aligned ENU bounds, shape ``(3,)`` each.
    convex : list of bool, optional
        Whether each caster is convex (it cannot shadow itself; see the module's
        docstring). None: none is, every caster's whole shadow volume is kept.

    boxes_only : bool, default False
        Return the boxes whose union is the region instead of its bounding box.

    Returns
    -------
    PixelRegion, ndarray or None
        The region's bounding box; with ``boxes_only`` its parts, shape ``(M, 4)``: rows
        ``row0, row1, col0, col1`` (inclusive, inside the image). None when no cast shadow can be seen.
    """
    suns = np.asarray(sun_enu, dtype=float).reshape(-1, 3)
    suns = suns[suns[:, 2] > 0]  # a sun below the horizon casts nothing
    if not len(suns) or not bounds:
        return None
    lo = np.array([b[0] for b in bounds], dtype=float)
    hi = np.array([b[1] for b in bounds], dtype=float)
    hull = _shadow_volumes(lo, hi, suns, ground_z)
    if convex is not None and np.any(convex):
        hull = _receiving_sets(hull, lo, hi, np.asarray(convex, dtype=bool), suns, ground_z)
        if hull is None:
            return None
    parts, _ = _volume_parts(camera, hull)
    if len(parts) == 0:
        return None
    return parts if boxes_only else PixelRegion.bounding(parts)


def cast_shadow_regions(camera: CameraFrame, items: list[list[tuple[np.ndarray, np.ndarray]]], sun_enu: np.ndarray,
                        ground_z: float) -> list[PixelRegion | None]:
    """:func:`cast_shadow_region` of each item's casters (bounds; none taken for convex) under sun ``sun_enu``,
    every item at once: the region that can hold the shadows of that item alone (None: none seen)."""
    out: list[PixelRegion | None] = [None] * len(items)
    owner = np.array([k for k, b in enumerate(items) for _ in b], dtype=np.int64)
    if sun_enu[2] <= 0 or len(owner) == 0:
        return out
    lo = np.array([b[0] for bs in items for b in bs], dtype=float)
    hi = np.array([b[1] for bs in items for b in bs], dtype=float)
    parts, which = _volume_parts(camera, _shadow_volumes(lo, hi, np.reshape(sun_enu, (1, 3)), ground_z))
    item = owner[which]
    for k in np.unique(item):
        out[int(k)] = PixelRegion.bounding(parts[item == k])
    return out


def _shadow_volumes(lo: np.ndarray, hi: np.ndarray, suns: np.ndarray, ground_z: float) -> np.ndarray:
    """Each box's 8 corners, then their ground shadows along each sun of ``suns`` (shape ``(S, 3)``,
    z > 0): shape ``(N, 8 + 8 S, 3)``, ``(N, 16, 3)`` for one sun. Their hull holds the box's shadow
    volume under each sun."""
    corners = np.where(_CORNER_INDEX[None] == 1, hi[:, None, :], lo[:, None, :])  # (N, 8, 3)
    drop = np.maximum(corners[..., 2] - ground_z, 0.0)
    return np.concatenate([corners] + [corners - (drop / s[2])[..., None] * s for s in suns], axis=1)


def _volume_parts(camera: CameraFrame, hull: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The image box of each point set ``hull[k]`` (``(M, K, 3)``) that can be seen: rows ``row0, row1,
    col0, col1`` (inclusive, inside the image), shape ``(P, 4)``, and the ``k`` of each."""
    w, h = camera.width_px, camera.height_px
    depth = (hull - camera.position) @ camera.forward
    span = np.ptp(hull, axis=1).max(axis=1) + np.abs(depth).max(axis=1)
    near = np.maximum(_MIN_DEPTH, 1e-9 * span)[:, None]
    in_front = depth >= near
    boxes = []  # (c0, c1, r0, r1) of each object's volume, before clipping to the image
    whole = in_front.all(axis=1)
    partial = np.flatnonzero(in_front.any(axis=1) & ~whole)
    if whole.any():
        # Entirely in front of the camera (the usual case): all objects at once.
        col, row, _ = camera.project(hull[whole].reshape(-1, 3))
        col, row = col.reshape(-1, hull.shape[1]), row.reshape(-1, hull.shape[1])
        boxes.append(np.column_stack([col.min(1), col.max(1), row.min(1), row.max(1)]))
    for k in partial:
        clipped = _clip_in_front(camera, hull[k])
        col, row, _ = camera.project(clipped)
        boxes.append(np.array([[col.min(), col.max(), row.min(), row.max()]]))
    if not boxes:
        return np.zeros((0, 4), dtype=np.int64), np.zeros(0, dtype=np.int64)
    b = np.vstack(boxes)
    which = np.concatenate([np.flatnonzero(whole), partial])
    c0 = np.floor(b[:, 0] - 0.5) - _MARGIN_PX
    c1 = np.ceil(b[:, 1] - 0.5) + _MARGIN_PX
    r0 = np.floor(b[:, 2] - 0.5) - _MARGIN_PX
    r1 = np.ceil(b[:, 3] - 0.5) + _MARGIN_PX
    seen = (c1 >= 0) & (r1 >= 0) & (c0 <= w - 1) & (r0 <= h - 1)
    parts = np.column_stack([np.maximum(r0[seen], 0), np.minimum(r1[seen], h - 1),
                             np.maximum(c0[seen], 0), np.minimum(c1[seen], w - 1)]).astype(np.int64)
    return parts, which[seen]


def _receiving_sets(hull: np.ndarray, lo: np.ndarray, hi: np.ndarray, convex: np.ndarray, suns: np.ndarray,
                    ground_z: float) -> np.ndarray | None:
    """Point sets, shape ``(M, 8 + 8 S, 3)`` for ``S`` suns (``suns``, shape ``(S, 3)``), whose projected hulls
    together bound every cast shadow under each sun.

    A non-convex caster keeps its whole volume ``hull[k]``. A convex one gives the
    ground shadow of its box above the ground (a ray from a ground point towards the
    sun meets it only above the ground) and, for every other caster ``j`` whose box
    meets the box around its volume, the intersection of the two boxes: its shadow
    on ``j`` lies in ``j`` and in its volume.
    """
    if len(convex) != len(lo):
        raise ValueError("convex needs one flag a caster")
    sets = [hull[~convex]]
    copies = hull.shape[1] // 8  # each set padded to the hull's points by repeating its own
    vol_lo, vol_hi = hull.min(axis=1), hull.max(axis=1)
    for k in np.flatnonzero(convex):
        top = hi[k, 2]
        if top > ground_z:
            above_lo = np.array([lo[k, 0], lo[k, 1], max(lo[k, 2], ground_z)])
            c = box_corners(above_lo, np.array([hi[k, 0], hi[k, 1], top]))
            ground = [c - ((c[:, 2] - ground_z) / s[2])[:, None] * s for s in suns]
            sets.append(np.concatenate(ground[:1] + ground)[None])
        meet_lo = np.maximum(lo, vol_lo[k])
        meet_hi = np.minimum(hi, vol_hi[k])
        meets = np.all(meet_lo <= meet_hi, axis=1)
        meets[k] = False
        for j in np.flatnonzero(meets):
            c = box_corners(meet_lo[j], meet_hi[j])
            sets.append(np.concatenate([c] * copies)[None])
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


def cover_rectangles(mask: np.ndarray, *, max_parts: int = 4, min_saving_px: int = 4096) -> list[PixelRegion]:
    """A few rectangles that together cover every True pixel of ``mask``, with fewer pixels than its
    bounding box: each is traced as a window of its own (one POV-Ray process a rectangle).

    The bounding box is cut in two (along the row or column that leaves the smallest sum of the two
    halves' bounding boxes) and each half again, while a cut saves at least ``min_saving_px`` pixels
    and there are fewer than ``max_parts`` rectangles. Rectangles never overlap.

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)
        The pixels to cover (e.g. the union of a batch's :func:`cast_shadow_region` boxes).
    max_parts : int, keyword-only
        Most rectangles returned.
    min_saving_px : int, keyword-only
        Fewest pixels a cut must save (a window costs a POV-Ray process).

    Returns
    -------
    list of PixelRegion
        Empty when ``mask`` has no True pixel.

    Examples
    --------
    >>> m = np.zeros((4, 6), bool); m[0, 0] = m[3, 5] = True
    >>> cover_rectangles(m, min_saving_px=1)
    [PixelRegion(row0=0, row1=0, col0=0, col1=0), PixelRegion(row0=3, row1=3, col0=5, col1=5)]
    >>> cover_rectangles(m)
    [PixelRegion(row0=0, row1=3, col0=0, col1=5)]
    """
    mask = np.asarray(mask, dtype=bool)
    whole = _bbox(mask, 0, mask.shape[0] - 1, 0, mask.shape[1] - 1)
    if whole is None:
        return []
    parts = [whole]
    while len(parts) < max_parts:
        cuts = [(p.pixels - c[0], n, c) for n, p in enumerate(parts) if (c := _best_cut(mask, p)) is not None]
        if not cuts:
            break
        saving, n, (_, a, b) = max(cuts, key=lambda x: x[0])
        if saving < min_saving_px:
            break
        parts[n : n + 1] = [a, b]
    return parts


def _bbox(mask: np.ndarray, r0: int, r1: int, c0: int, c1: int) -> PixelRegion | None:
    """The box around the True pixels of ``mask`` in rows ``r0..r1``, columns ``c0..c1`` (None: none)."""
    sub = mask[r0 : r1 + 1, c0 : c1 + 1]
    rows, cols = np.flatnonzero(sub.any(axis=1)), np.flatnonzero(sub.any(axis=0))
    if len(rows) == 0:
        return None
    return PixelRegion(r0 + int(rows[0]), r0 + int(rows[-1]), c0 + int(cols[0]), c0 + int(cols[-1]))


def _best_cut(mask: np.ndarray, box: PixelRegion) -> tuple[int, PixelRegion, PixelRegion] | None:
    """The cut of ``box`` along a row or a column that leaves the fewest pixels in the two halves' boxes:
    (those pixels, the two boxes), or None when no cut leaves True pixels on both sides."""
    sub = mask[box.row0 : box.row1 + 1, box.col0 : box.col1 + 1]
    best = None
    for axis in (0, 1):
        m = sub if axis == 0 else sub.T
        n, width = m.shape
        any_ = m.any(axis=1)
        idx = np.arange(width)
        lo = np.where(m, idx, width).min(axis=1)  # each line's first and last True
        hi = np.where(m, idx, -1).max(axis=1)
        line = np.arange(n)
        # Extent of lines [0, k) (head) and [k, n) (tail) for every cut k = 1 … n-1.
        h_first = np.minimum.accumulate(np.where(any_, line, n))
        h_last = np.maximum.accumulate(np.where(any_, line, -1))
        h_lo, h_hi = np.minimum.accumulate(lo), np.maximum.accumulate(hi)
        t_first = np.minimum.accumulate(np.where(any_, line, n)[::-1])[::-1]
        t_last = np.maximum.accumulate(np.where(any_, line, -1)[::-1])[::-1]
        t_lo = np.minimum.accumulate(lo[::-1])[::-1]
        t_hi = np.maximum.accumulate(hi[::-1])[::-1]
        k = np.arange(1, n)
        head = np.where(h_last[k - 1] >= 0, (h_last[k - 1] - h_first[k - 1] + 1) * (h_hi[k - 1] - h_lo[k - 1] + 1), 0)
        tail = np.where(t_last[k] >= 0, (t_last[k] - t_first[k] + 1) * (t_hi[k] - t_lo[k] + 1), 0)
        ok = (head > 0) & (tail > 0)
        if not ok.any():
            continue
        cost = np.where(ok, head + tail, np.iinfo(np.int64).max)
        j = int(np.argmin(cost))
        if best is None or cost[j] < best[0]:
            cut = int(k[j])
            if axis == 0:
                a = _bbox(mask, box.row0, box.row0 + cut - 1, box.col0, box.col1)
                b = _bbox(mask, box.row0 + cut, box.row1, box.col0, box.col1)
            else:
                a = _bbox(mask, box.row0, box.row1, box.col0, box.col0 + cut - 1)
                b = _bbox(mask, box.row0, box.row1, box.col0 + cut, box.col1)
            best = (int(cost[j]), a, b)
    return best


def disjoint_groups(regions: list[list[PixelRegion | None]]) -> list[list[int]]:
    """Items put together in groups whose regions never share a pixel in any one frame: a greedy colouring.

    Where only the items of a group cast shadows, a shadowed pixel in item ``k``'s region of a frame is
    ``k``'s shadow when no other item of the group has a region there in that frame: one pass a group
    then tells every member's shadow apart (:mod:`shadowgt.truth.instances`).

    Parameters
    ----------
    regions : list of list of PixelRegion or None
        ``regions[k][f]``: where item ``k``'s shadow can be in frame ``f`` (None: nowhere); the same
        frames for every item.

    Returns
    -------
    list of list of int
        Every item in exactly one group, each group's items in increasing order. The largest items
        (pixels summed over the frames) are placed first, each into the first group it fits.

    Examples
    --------
    >>> a, b, c = PixelRegion(0, 9, 0, 9), PixelRegion(5, 14, 5, 14), PixelRegion(20, 29, 0, 9)
    >>> disjoint_groups([[a, None], [b, None], [c, None]])
    [[0, 2], [1]]
    >>> disjoint_groups([[a, c], [c, a]])  # apart in each frame, although each frame holds both boxes
    [[0, 1]]
    """
    n = len(regions)
    frames = max((len(r) for r in regions), default=0)
    if any(len(r) != frames for r in regions):
        raise ValueError("every item needs one region (or None) a frame")
    box = np.zeros((n, frames, 4), dtype=np.int64)
    seen = np.zeros((n, frames), dtype=bool)
    for k, per in enumerate(regions):
        for f, r in enumerate(per):
            if r is not None:
                box[k, f], seen[k, f] = (r.row0, r.row1, r.col0, r.col1), True
    a, b = box[:, None], box[None, :]
    # meets[k, j]: some frame has both regions and they share a pixel there.
    meets = ((a[..., 0] <= b[..., 1]) & (b[..., 0] <= a[..., 1]) & (a[..., 2] <= b[..., 3]) & (b[..., 2] <= a[..., 3])
             & seen[:, None] & seen[None, :]).any(axis=2)
    size = ((box[..., 1] - box[..., 0] + 1) * (box[..., 3] - box[..., 2] + 1) * seen).sum(axis=1)
    groups: list[list[int]] = []
    for k in sorted(range(n), key=lambda k: (-int(size[k]), k)):
        g = next((g for g in groups if not meets[k, g].any()), None)
        if g is None:
            groups.append([k])
        else:
            g.append(k)
    return [sorted(g) for g in groups]
