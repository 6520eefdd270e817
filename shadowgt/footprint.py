"""A mesh's footprint seen from above: the convex hull of its vertices' horizontal coordinates.

Computed once, when the mesh is parsed (where :mod:`shadowgt.assets` parses it), and kept in the
asset's record as ``footprint_hull_m``, so that a client (the lab's top-down sketch) draws the
mesh at its true size without reading the mesh. The hull is in the file's own axes and units
for each ``up_axis`` the request may give: ``"z"`` (file x, y) and ``"y"`` (glTF's: file x, −z,
as :func:`shadowgt.scene` reads it); a client applies ``scale``, ``yaw_deg`` (counter-clockwise
seen from above) and ``position_m`` as the scene does.
"""

from __future__ import annotations

import numpy as np

MAX_HULL_POINTS = 256
"""Most corners kept: a hull with more is simplified (shapely, within 0.1 % of its diameter)."""


def convex_hull_xy(points_xy: np.ndarray) -> list[list[float]]:
    """The convex hull of 2-D points, counter-clockwise, as ``[[x, y], ...]`` (no repeated first point).

    Parameters
    ----------
    points_xy : numpy.ndarray
        Shape ``(N, 2)``, metres (or the file's units).

    Returns
    -------
    list of [float, float]
        At most :data:`MAX_HULL_POINTS` corners; fewer than three when the points are collinear.
    """
    from shapely.geometry import MultiPoint, Polygon

    pts = np.unique(np.asarray(points_xy, dtype=float).reshape(-1, 2), axis=0)
    hull = MultiPoint(pts).convex_hull
    if not isinstance(hull, Polygon):
        return [[float(x), float(y)] for x, y in np.asarray(hull.coords)[:2]]
    if len(hull.exterior.coords) - 1 > MAX_HULL_POINTS:
        x0, y0, x1, y1 = hull.bounds
        hull = hull.simplify(1e-3 * max(x1 - x0, y1 - y0))
    ring = hull.exterior
    coords = np.asarray(ring.coords)[:-1]
    if not ring.is_ccw:
        coords = coords[::-1]
    return [[float(x), float(y)] for x, y in coords]


def footprint_hulls(vertices: np.ndarray) -> dict[str, list[list[float]]]:
    """The hull of a mesh's used vertices for each up axis: ``{"z": hull of (x, y), "y": hull of (x, −z)}``."""
    v = np.asarray(vertices, dtype=float).reshape(-1, 3)
    return {"z": convex_hull_xy(v[:, [0, 1]]), "y": convex_hull_xy(np.stack([v[:, 0], -v[:, 2]], axis=1))}
