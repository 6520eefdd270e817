"""Buildings from maps (GeoJSON in WGS84 lon/lat) and prisms with holes (courtyards).

References: a closed-form geodetic → ECEF → ENU conversion in numpy, the same
solid as a ``prism`` and as four ``box`` es, and the courtyard's shadow from hand
geometry (shadow length = height / tan elevation).
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from pydantic import ValidationError
from pyproj import Transformer

from shadowgt import settings as limits
from shadowgt.geo import lonlat_to_enu
from shadowgt.request import JobRequest, format_validation_errors
from shadowgt.scene import shadow_casters
from tests.conftest import BASE_REQUEST, make_request, render_known_suns

LOC = BASE_REQUEST["location"]
LAT0, LON0, H0 = LOC["latitude_deg"], LOC["longitude_deg"], float(LOC["elevation_m"])


def enu_closed_form(lon_deg, lat_deg, h_m, lat0_deg, lon0_deg, h0_m):
    """WGS84 geodetic → ECEF → local ENU, written out (Hofmann-Wellenhof et al., GNSS, §10.2)."""
    a = 6378137.0
    f = 1 / 298.257223563
    e2 = f * (2 - f)

    def ecef(lon, lat, h):
        lam, phi = np.radians(lon), np.radians(lat)
        n = a / np.sqrt(1 - e2 * np.sin(phi) ** 2)
        return np.stack([(n + h) * np.cos(phi) * np.cos(lam), (n + h) * np.cos(phi) * np.sin(lam),
                         (n * (1 - e2) + h) * np.sin(phi)], -1)

    lam0, phi0 = math.radians(lon0_deg), math.radians(lat0_deg)
    rot = np.array([[-math.sin(lam0), math.cos(lam0), 0.0],
                    [-math.sin(phi0) * math.cos(lam0), -math.sin(phi0) * math.sin(lam0), math.cos(phi0)],
                    [math.cos(phi0) * math.cos(lam0), math.cos(phi0) * math.sin(lam0), math.sin(phi0)]])
    d = ecef(np.asarray(lon_deg, float), np.asarray(lat_deg, float), np.asarray(h_m, float)) - ecef(lon0_deg, lat0_deg, h0_m)
    return d @ rot.T


@pytest.mark.parametrize("lat0, lon0, h0", [(LAT0, LON0, H0), (60.17, 24.94, 15.0), (-33.86, 151.21, 40.0),
                                             (0.0, 179.99, 0.0)])
def test_lonlat_to_enu_against_closed_form_at_2_km(lat0, lon0, h0):
    ang = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    # About 2 km from the origin in every direction.
    dlat = 2000.0 / 111_000 * np.sin(ang)
    dlon = 2000.0 / (111_000 * math.cos(math.radians(lat0))) * np.cos(ang)
    lon = ((lon0 + dlon + 180) % 360) - 180
    lat = lat0 + dlat
    got = lonlat_to_enu(lon, lat, origin_latitude_deg=lat0, origin_longitude_deg=lon0, origin_height_m=h0)
    want = enu_closed_form(lon, lat, np.full_like(lon, h0), lat0, lon0, h0)
    assert np.hypot(got[:, 0], got[:, 1]).min() > 1900
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-3)


def enu_to_lonlat(points_en):
    """East/north metres (at the origin's height) → [lon, lat]: builds GeoJSON for known ENU footprints."""
    tf = Transformer.from_pipeline(
        f"+proj=pipeline +step +proj=cart +ellps=WGS84 +step +proj=topocentric +ellps=WGS84 "
        f"+lat_0={LAT0} +lon_0={LON0} +h_0={H0}")
    pts = np.asarray(points_en, float)
    # Points on the ellipsoid at the origin's height lie below the ENU plane by the curvature drop.
    up = enu_closed_form(LON0, LAT0, H0, LAT0, LON0, H0)[2] - (pts[:, 0] ** 2 + pts[:, 1] ** 2) / (2 * 6371000.0)
    lon, lat, _ = tf.transform(pts[:, 0], pts[:, 1], up, direction="INVERSE")
    return [[float(a), float(b)] for a, b in zip(lon, lat)]


def ring(points):
    r = enu_to_lonlat(points)
    return r + r[:1]


SHELL = [[-6.0, -7.0], [6.0, -7.0], [6.0, 7.0], [-6.0, 7.0]]
COURT = [[-4.0, -5.0], [4.0, -5.0], [4.0, 5.0], [-4.0, 5.0]]
HEIGHT = 6.0
FOUR_BOXES = [
    {"type": "box", "center_m": [0.0, -6.0, HEIGHT / 2], "size_m": [12.0, 2.0, HEIGHT]},
    {"type": "box", "center_m": [0.0, 6.0, HEIGHT / 2], "size_m": [12.0, 2.0, HEIGHT]},
    {"type": "box", "center_m": [-5.0, 0.0, HEIGHT / 2], "size_m": [2.0, 10.0, HEIGHT]},
    {"type": "box", "center_m": [5.0, 0.0, HEIGHT / 2], "size_m": [2.0, 10.0, HEIGHT]},
]
OBLIQUE = {"position_m": [14.0, -22.0, 18.0], "look_at_m": [0.0, 0.0, 1.0], "hfov_deg": 55, "width_px": 160,
           "height_px": 120}
SUNS = [(180.0, 50.0), (135.0, 35.0), (250.0, 60.0), (20.0, 40.0), (90.0, 25.0)]


def courtyard_feature(height=HEIGHT, **props):
    return {"type": "Feature", "properties": {"height": height, **props},
            "geometry": {"type": "Polygon", "coordinates": [ring(SHELL), ring(COURT)]}}


def buildings(features, **kw):
    return {"type": "buildings", "geojson": {"type": "FeatureCollection", "features": features}, **kw}


def test_footprint_in_enu_matches_what_was_drawn():
    req = JobRequest.model_validate(make_request(scene={"objects": [buildings([courtyard_feature()])]}))
    ((_, shell, holes, height),) = req.scene.objects[0].footprints()
    np.testing.assert_allclose(shell, SHELL, atol=1e-5)
    np.testing.assert_allclose(holes[0], COURT, atol=1e-5)
    assert height == HEIGHT
    lo, hi = shadow_casters(req)[0]
    np.testing.assert_allclose(lo, [-6, -7, 0], atol=1e-5)
    np.testing.assert_allclose(hi, [6, 7, HEIGHT], atol=1e-5)


def test_geojson_building_equals_the_prism_of_its_converted_footprint(tmp_path):
    """An irregular footprint (and a courtyard) given as GeoJSON and as a prism with the converted polygon."""
    lon, lat = LON0 + 0.00005, LAT0 - 0.00003
    d = 0.00008
    outline = [[lon, lat], [lon + d, lat + 0.2 * d], [lon + 0.9 * d, lat + d], [lon + 0.1 * d, lat + 0.8 * d], [lon, lat]]
    inner = [[lon + 0.3 * d, lat + 0.3 * d], [lon + 0.6 * d, lat + 0.35 * d], [lon + 0.5 * d, lat + 0.6 * d],
             [lon + 0.3 * d, lat + 0.3 * d]]
    feature = {"type": "Feature", "properties": {"levels": 3},
               "geometry": {"type": "Polygon", "coordinates": [outline, inner]}}
    gj = buildings([feature], default_height_m=5.0, color=[0.4, 0.5, 0.6])
    to_en = lambda r: lonlat_to_enu(*np.array(r[:-1]).T, origin_latitude_deg=LAT0, origin_longitude_deg=LON0,  # noqa: E731
                                    origin_height_m=H0)[:, :2].tolist()
    prism = {"type": "prism", "footprint_m": to_en(outline), "holes_m": [to_en(inner)], "height_m": 5.0,
             "color": [0.4, 0.5, 0.6]}
    cam = {"position_m": [20.0, -18.0, 16.0], "look_at_m": [4.0, 4.0, 1.0], "hfov_deg": 55, "width_px": 160,
           "height_px": 120}
    a = render_known_suns(make_request(camera=cam, scene={"objects": [gj]}), SUNS, tmp_path / "gj")
    b = render_known_suns(make_request(camera=cam, scene={"objects": [prism]}), SUNS, tmp_path / "prism")
    assert sum(int(m.sum()) for m in b) > 500
    for sun, x, y in zip(SUNS, a, b):
        assert np.array_equal(x, y), sun


def test_courtyard_building_equals_four_boxes(tmp_path):
    """The GeoJSON courtyard building and the prism with a hole against the same solid as four boxes."""
    gj = buildings([courtyard_feature()])
    prism = {"type": "prism", "footprint_m": SHELL, "holes_m": [COURT], "height_m": HEIGHT}
    boxes = render_known_suns(make_request(camera=OBLIQUE, scene={"objects": FOUR_BOXES}), SUNS, tmp_path / "boxes")
    assert sum(int(b.sum()) for b in boxes) > 1000
    for name, obj in (("geojson", gj), ("prism", prism)):
        got = render_known_suns(make_request(camera=OBLIQUE, scene={"objects": [obj]}), SUNS, tmp_path / name)
        for sun, a, b in zip(SUNS, got, boxes):
            differ = int((a != b).sum())
            # The footprint went through lon/lat and back (µm): at most a few ties on edges.
            assert differ <= (0 if name == "prism" else 3), f"{name}, sun {sun}: {differ} pixels differ"


@pytest.mark.parametrize("elevation_deg", [40.0, 50.0, 65.0])
def test_courtyard_shadow_area_against_hand_geometry(tmp_path, elevation_deg):
    """Sun due south: the south wall's shadow covers the courtyard's full width for height / tan(elevation)."""
    h_cam, hfov, n = 30.0, 40.0, 160
    cam = {"position_m": [0.0, 0.0, h_cam], "look_at_m": [0.0, 0.0, 0.0], "up_m": [0.0, 1.0, 0.0], "hfov_deg": hfov,
           "width_px": n, "height_px": n}
    (mask,) = render_known_suns(make_request(camera=cam, scene={"objects": [buildings([courtyard_feature()])]}),
                                [(180.0, elevation_deg)], tmp_path)
    gsd = 2 * h_cam * math.tan(math.radians(hfov / 2)) / n  # metres a pixel on the ground
    # Pixel centres → ground (x east, y north); image row 0 is north (up_m = +y).
    c = (np.arange(n) + 0.5 - n / 2) * gsd
    x, y = np.meshgrid(c, -c)
    court = (np.abs(x) < 4.0) & (np.abs(y) < 5.0)
    length = HEIGHT / math.tan(math.radians(elevation_deg))
    want_m2 = 8.0 * length
    got_m2 = mask[court].sum() * gsd * gsd
    assert abs(got_m2 - want_m2) <= 2 * (8.0 + 2 * length) * gsd, (got_m2, want_m2)  # within a pixel of the outline
    # And where: from the south wall northwards.
    inside = mask & court
    assert inside[y > -5.0 + length + gsd].sum() == 0
    assert inside[(y < -5.0 + length - gsd) & court].all()


def test_multipolygon_and_feature_heights():
    d = 0.00005
    poly = lambda x, y: [[[x, y], [x + d, y], [x + d, y + d], [x, y + d], [x, y]]]  # noqa: E731
    fc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"h": "12.5"},
         "geometry": {"type": "MultiPolygon", "coordinates": [poly(LON0, LAT0), poly(LON0 + 2 * d, LAT0)]}},
        {"type": "Feature", "properties": {"h": 7}, "geometry": {"type": "Polygon", "coordinates": poly(LON0, LAT0 + 2 * d)}},
        {"type": "Feature", "properties": {"h": "tall"}, "geometry": {"type": "Polygon", "coordinates": poly(LON0, LAT0 - 2 * d)}},
    ]}
    req = JobRequest.model_validate(make_request(scene={"objects": [
        {"type": "buildings", "geojson": fc, "height_property": "h", "default_height_m": 3.0, "base_z_m": 1.0}]}))
    heights = [h for *_, h in req.scene.objects[0].footprints()]
    assert heights == [12.5, 12.5, 7.0, 3.0]
    assert [tuple(hi.round(6))[2] for _, hi in shadow_casters(req)] == [13.5, 13.5, 8.0, 4.0]


def _errors(req) -> list[str]:
    with pytest.raises(ValidationError) as e:
        JobRequest.model_validate(req)
    return format_validation_errors(e.value)


OBJ = "scene.objects.0.buildings"
FEAT = f"{OBJ}.geojson.features.0"


def _bad(change):
    f = courtyard_feature()
    change(f)
    return make_request(scene={"objects": [buildings([f])]})


def _set_coord(ring_index, point_index, value):
    return lambda f: f["geometry"]["coordinates"][ring_index].__setitem__(point_index, value)


@pytest.mark.parametrize("change, loc, reason", [
    (lambda f: f["properties"].pop("height"), f"{FEAT}.properties.height", "needs a height"),
    (lambda f: f["properties"].__setitem__("height", float("nan")), f"{FEAT}.properties.height", "needs a height"),
    (lambda f: f["properties"].__setitem__("height", -3), f"{FEAT}.properties.height", "needs a height"),
    (lambda f: f["properties"].__setitem__("height", True), f"{FEAT}.properties.height", "needs a height"),
    (lambda f: f["properties"].__setitem__("height", 1e309), f"{FEAT}.properties.height", "needs a height"),
    (lambda f: f["properties"].__setitem__("height", 5000), f"{FEAT}.properties.height", "needs a height"),
    (lambda f: f.__setitem__("properties", None), f"{FEAT}.properties.height", "needs a height"),
    (lambda f: f["geometry"].__setitem__("type", "LineString"), f"{FEAT}.geometry.type", "Polygon"),
    (lambda f: f.__setitem__("geometry", None), f"{FEAT}.geometry.type", "Polygon"),
    (lambda f: f.__setitem__("type", "Point"), f"{FEAT}.type", "Feature"),
    (_set_coord(0, 1, [float("nan"), 20.0]), f"{FEAT}.geometry.coordinates.0.1", "longitude"),
    (_set_coord(0, 1, [LON0, 91.0]), f"{FEAT}.geometry.coordinates.0.1", "latitude"),
    (_set_coord(0, 1, [10 ** 400, 20.0]), f"{FEAT}.geometry.coordinates.0.1", "longitude"),
    (lambda f: f["properties"].__setitem__("height", 10 ** 400), f"{FEAT}.properties.height", "needs a height"),
    (_set_coord(0, 1, [LON0]), f"{FEAT}.geometry.coordinates.0.1", "position"),
    (_set_coord(0, 1, ["a", "b"]), f"{FEAT}.geometry.coordinates.0.1", "position"),
    (_set_coord(0, 1, [True, 20.0]), f"{FEAT}.geometry.coordinates.0.1", "position"),
    (lambda f: f["geometry"]["coordinates"].__setitem__(0, [[LON0, LAT0]]), f"{FEAT}.geometry.coordinates.0", "at least 4"),
    # A bow tie: the outline crosses itself.
    (lambda f: f["geometry"]["coordinates"].__setitem__(0, ring([[-6, -7], [6, 7], [6, -7], [-6, 7]])),
     f"{FEAT}.geometry.coordinates.0", "not a simple polygon"),
    # The courtyard pokes out of the building.
    (lambda f: f["geometry"]["coordinates"].__setitem__(1, ring([[-4, -5], [8, -5], [8, 5], [-4, 5]])),
     f"{FEAT}.geometry.coordinates.1", "inside the outer ring"),
    # Two courtyards overlapping.
    (lambda f: f["geometry"]["coordinates"].append(ring([[-3, -4], [3, -4], [3, 4], [-3, 4]])),
     f"{FEAT}.geometry.coordinates.2", "overlaps"),
    (lambda f: f["geometry"].__setitem__("coordinates", []), f"{FEAT}.geometry.coordinates", "linear rings"),
])
def test_bad_features_name_their_field(change, loc, reason):
    lines = _errors(_bad(change))
    assert any(line.startswith(loc + ":") and reason in line for line in lines), lines


@pytest.mark.parametrize("geojson, loc", [
    ({"type": "Polygon", "coordinates": []}, f"{OBJ}.geojson.type"),
    ({"type": "FeatureCollection"}, f"{OBJ}.geojson.features"),
    ({"type": "FeatureCollection", "features": [7]}, f"{OBJ}.geojson.features.0.type"),
    ([], f"{OBJ}.geojson"),
])
def test_bad_collections_name_their_field(geojson, loc):
    lines = _errors(make_request(scene={"objects": [{"type": "buildings", "geojson": geojson}]}))
    assert any(line.startswith(loc) for line in lines), lines


def test_a_single_feature_and_its_missing_height():
    f = courtyard_feature()
    f["properties"] = {}
    lines = _errors(make_request(scene={"objects": [{"type": "buildings", "geojson": f}]}))
    assert lines[0].startswith(f"{OBJ}.geojson.properties.height: needs a height"), lines
    ok = make_request(scene={"objects": [{"type": "buildings", "geojson": f, "default_height_m": 4.0}]})
    assert JobRequest.model_validate(ok).scene.objects[0].footprints()[0][3] == 4.0


def test_feature_and_vertex_limits(monkeypatch):
    monkeypatch.setattr(limits, "MAX_BUILDING_FEATURES", 2)
    lines = _errors(make_request(scene={"objects": [buildings([courtyard_feature()] * 3)]}))
    assert lines[0].startswith(f"{OBJ}.geojson.features: at most 2 features"), lines
    monkeypatch.setattr(limits, "MAX_BUILDING_VERTICES", 12)
    lines = _errors(make_request(scene={"objects": [buildings([courtyard_feature()] * 2)]}))
    assert lines[0].startswith(f"{OBJ}.geojson.features.1.geometry.coordinates: the buildings have more than 12"), lines


def test_footprints_far_away_are_refused():
    f = courtyard_feature()
    f["geometry"]["coordinates"] = [[[10.0, 10.0], [10.001, 10.0], [10.001, 10.001], [10.0, 10.0]]]
    lines = _errors(make_request(scene={"objects": [buildings([f])]}))
    assert lines[0].startswith("scene.objects.0.geojson: footprints must lie within"), lines


HOLES = "scene.objects.0.prism.holes_m"


@pytest.mark.parametrize("holes, loc, reason", [
    ([[[-4, -5], [8, -5], [8, 5], [-4, 5]]], f"{HOLES}.0", "inside the outer ring"),
    ([[[-4, -5], [4, 5], [4, -5], [-4, 5]]], f"{HOLES}.0", "not a simple polygon"),
    ([COURT, [[-1, -1], [1, -1], [1, 1], [-1, 1]]], f"{HOLES}.1", "overlaps"),
    ([[[-4, -5], [-2, -5], [-2, -3]], [[-2, -3], [0, -3], [0, 0], [-2, 0]]], None, None),  # touching at a point: OGC-valid
    ([[[-4, -5], [4, -5], [4, -5]]], f"{HOLES}.0", "3 distinct"),
    ([[[-4, -5], [4, -5], [4, float("nan")]]], f"{HOLES}.0.2.1", "finite"),
    ([[[-4, -5], [4, -5], [0, 0]]] * (limits.MAX_POLYGON_HOLES + 1), HOLES, "at most"),
    ([[[-6, -7], [-2, -7], [-2, -3]]], f"{HOLES}.0", "overlaps or touches"),  # shares the outline's corner and edge
])
def test_prism_holes_rules(holes, loc, reason):
    req = make_request(scene={"objects": [{"type": "prism", "footprint_m": SHELL, "height_m": 3.0, "holes_m": holes}]})
    if loc is None:
        JobRequest.model_validate(req)
        return
    lines = _errors(req)
    assert any(line.startswith(loc) and reason in line for line in lines), lines
