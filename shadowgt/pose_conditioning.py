"""How well a set of pose points fixes the camera, in plain words: warnings for a solved pose.

A pose from points that lie almost on one line leaves the rotation about that line barely fixed
(a 1 mm spread across a 2 m line put the camera metres off with half a pixel of noise), and points
bunched in a corner of the picture fix the distance badly. :func:`pose_warnings` says so, names
the points, and says where points would help: off the line, at a place it names in world metres,
and in the parts of the picture the points leave empty. Each warning is ``{"loc", "msg"}`` like
a 422's error (``loc`` starts with ``"points"``).
"""

from __future__ import annotations

import numpy as np

from shadowgt import settings as limits


def _fmt(p) -> str:
    return "(" + ", ".join(f"{(x if abs(x) >= 0.005 else 0.0):.2f}" for x in p) + ")"


def _line_warning(world_m: np.ndarray) -> dict | None:
    centre = world_m.mean(axis=0)
    _, s, vt = np.linalg.svd(world_m - centre, full_matrices=True)
    if s[0] <= 0 or s[1] / s[0] >= limits.POSE_WARN_LINE_RATIO:
        return None
    along = vt[0]
    t = (world_m - centre) @ along
    a, b = int(np.argmin(t)), int(np.argmax(t))
    length = float(t[b] - t[a])
    across = float(np.abs((world_m - centre) - np.outer(t, along)).max()) * 2
    # Off the line, on the ground's plane where the line allows (points are mostly clicked on the ground).
    side = np.cross(along, [0.0, 0.0, 1.0])
    if np.linalg.norm(side) < 0.2:
        side = vt[1]
    side /= np.linalg.norm(side)
    reach = max(1.0, length / 2)
    where = centre + reach * side
    return {"loc": ["points"], "msg": (
        f"the world points lie almost on one line (from point {a} to point {b}, {length:.2f} m long and only "
        f"{across * 1000:.1f} mm across): the camera can turn about that line and still see them where they were "
        f"clicked, so the pose is poorly fixed. Add points away from the line, e.g. near {_fmt(where)} m or "
        f"{_fmt(centre - reach * side)} m ({reach:.1f} m to either side of it), or any corner of a building or a "
        f"marking off it")}


def _sigma_warning(position_m, sigma_m, world_m: np.ndarray) -> dict | None:
    sigma = np.asarray(sigma_m, dtype=float)
    if not np.isfinite(sigma).all():
        return {"loc": ["position_m"], "msg": "the position's uncertainty cannot be estimated: the points do not "
                                              "fix the pose; add points spread over the picture and over depth"}
    distance = float(np.linalg.norm(world_m.mean(axis=0) - np.asarray(position_m, dtype=float)))
    worst = float(sigma.max())
    if worst <= limits.POSE_WARN_SIGMA_SHARE * max(distance, 1e-9):
        return None
    axis = "xyz"[int(np.argmax(sigma))]
    return {"loc": ["position_m"], "msg": (
        f"the camera's position is uncertain by ±{worst:.2f} m (along {axis}) at {distance:.1f} m from the points: "
        f"add points spread over the picture and over depth (near and far), and check the clicks")}


def _picture_warning(image_px: np.ndarray, width_px: int, height_px: int) -> dict | None:
    lo, hi = image_px.min(axis=0), image_px.max(axis=0)
    share = float(np.prod(np.clip(hi - lo, 0, None)) / max(1.0, width_px * height_px))
    if share >= limits.POSE_WARN_PICTURE_SHARE:
        return None
    cu, cv = (lo + hi) / 2
    empty = []
    for name, (u, v) in {"top left": (0, 0), "top right": (width_px, 0), "bottom left": (0, height_px),
                         "bottom right": (width_px, height_px)}.items():
        if abs(u - cu) > width_px / 4 or abs(v - cv) > height_px / 4:
            empty.append(name)
    return {"loc": ["points"], "msg": (
        f"the points cover only {share * 100:.0f} % of the picture: add points in the {', '.join(empty) or 'rest'} "
        f"of it")}


def pose_warnings(image_px, world_m, *, position_m, position_sigma_m, width_px: int | None = None,
                  height_px: int | None = None) -> list[dict]:
    """Warnings for a solved pose: points nearly on one line, a position poorly fixed, points bunched.

    Parameters
    ----------
    image_px : array_like, shape (N, 2)
        The points in the picture, pixels.
    world_m : array_like, shape (N, 3)
        The same points in the world, ENU metres.
    position_m, position_sigma_m : array_like, shape (3,)
        The solved camera centre and its standard error per axis, metres.
    width_px, height_px : int, optional
        The picture's size (for where points are missing in it).

    Returns
    -------
    list of dict
        ``{"loc": [...], "msg": str}``, worst first; empty for a well-fixed pose.
    """
    world = np.asarray(world_m, dtype=float).reshape(-1, 3)
    image = np.asarray(image_px, dtype=float).reshape(-1, 2)
    found = [_line_warning(world), _sigma_warning(position_m, position_sigma_m, world)]
    if width_px and height_px:
        found.append(_picture_warning(image, width_px, height_px))
    return [w for w in found if w]
