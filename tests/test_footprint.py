"""A mesh's footprint hull (shadowgt/footprint.py) against scipy's convex hull, and on the asset record."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull
from shapely.geometry import Point, Polygon

from shadowgt.assets import parse_asset
from shadowgt.footprint import convex_hull_xy, footprint_hulls

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_the_hull_is_scipys_hull():
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(400, 2)) * [3.0, 1.0]
    hull = np.array(convex_hull_xy(pts))
    ref = ConvexHull(pts)
    assert abs(Polygon(hull).area - ref.volume) < 1e-9 * ref.volume
    assert set(map(tuple, hull)) == set(map(tuple, pts[ref.vertices]))
    assert Polygon(hull).exterior.is_ccw
    assert all(Polygon(hull).buffer(1e-9).contains(Point(p)) for p in pts)


def test_each_up_axis_has_its_hull_on_the_record():
    data = (EXAMPLES / "campus_pavilion.obj").read_bytes()
    parsed = parse_asset(data, "campus_pavilion.obj")
    rec = parsed.info.public()
    assert rec["id"] == hashlib.sha256(data).hexdigest()
    v = parsed.vertices
    assert abs(Polygon(rec["footprint_hull_m"]["z"]).area - ConvexHull(v[:, :2]).volume) < 1e-9
    # up_axis "y": the file's (x, -z) is the scene's (x, y).
    assert abs(Polygon(rec["footprint_hull_m"]["y"]).area - ConvexHull(np.c_[v[:, 0], -v[:, 2]]).volume) < 1e-9
    assert footprint_hulls(v) == rec["footprint_hull_m"]
    # Its north-south extent is the file's −z (glTF's forward is south), not z.
    ys = [q[1] for q in rec["footprint_hull_m"]["y"]]
    assert np.isclose(min(ys), -v[:, 2].max()) and np.isclose(max(ys), -v[:, 2].min())


def test_a_flat_strip_of_vertices_has_no_area():
    hull = convex_hull_xy(np.array([[0, 0], [1, 1], [2, 2.0]]))
    assert len(hull) == 2
