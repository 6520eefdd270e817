"""Checks of footprint polygons (prisms, buildings): simple rings with area, holes inside their outline."""

from __future__ import annotations

import re

import shapely

from shadowgt.request.base import RequestFieldError


def _geos_reason(polygon, x0: float, y0: float) -> str:
    """GEOS's reason, e.g. ``Self-intersection at [2.4, 0]``, in the request's own coordinates."""
    reason = shapely.is_valid_reason(polygon)
    m = re.fullmatch(r"([A-Za-z -]+)\[(\S+) (\S+)\]", reason)
    if m is None:
        return reason
    return f"{m.group(1).strip().lower()} at [{float(m.group(2)) + x0:g}, {float(m.group(3)) + y0:g}]"


def _open_ring(ring) -> list[tuple[float, float]]:
    """A ring's vertices without the repeated closing one (GeoJSON rings repeat it)."""
    pts = [(float(p[0]), float(p[1])) for p in ring]
    if len(pts) > 1 and pts[0] == pts[-1]:
        pts = pts[:-1]
    return pts


def check_polygon_rings(shell, holes, *, loc: tuple) -> None:
    """Check a polygon with holes with shapely; a RequestFieldError naming ``loc`` (+ the ring) when bad.

    ``shell`` must be a simple polygon with area; each hole a simple ring with
    area, inside the shell, sharing no area or edge with another hole (a
    single touching point, which OGC allows, is accepted).
    """
    from shapely import Polygon
    from shapely.validation import explain_validity

    shell = _open_ring(shell)
    outer = Polygon(shell)
    if len(set(shell)) < 3 or not outer.is_valid or outer.area <= 0.0:
        raise RequestFieldError(loc[:-1] + ("footprint_m",) if loc[-1] == "holes_m" else loc + (0,),
                                f"the outer ring is not a simple polygon with area ({explain_validity(outer)})")
    for k, hole in enumerate(holes):
        where = loc + (k,) if loc[-1] == "holes_m" else loc + (k + 1,)
        ring = _open_ring(hole)
        if len(ring) < 3 or len(set(ring)) != len(ring):
            raise RequestFieldError(where, "a hole needs at least 3 distinct vertices, none repeated")
        inner = Polygon(ring)
        if not inner.is_valid or inner.area <= 0.0:
            raise RequestFieldError(where, f"the hole is not a simple polygon with area ({explain_validity(inner)})")
        if not outer.contains(inner):
            raise RequestFieldError(where, "the hole must lie inside the outer ring")
        whole = Polygon(shell, [_open_ring(h) for h in holes[: k + 1]])
        if not whole.is_valid:
            raise RequestFieldError(where, f"the hole overlaps or touches another ring ({explain_validity(whole)})")
