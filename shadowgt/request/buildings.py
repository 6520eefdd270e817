"""Building footprints from a map: the ``buildings`` scene object and its GeoJSON reading."""

from __future__ import annotations

import math
import re
from typing import Annotated, Any, Literal

from pydantic import Field, PrivateAttr, model_validator

from shadowgt import settings as limits
from shadowgt.request.base import Number, RequestFieldError
from shadowgt.request.location import Location
from shadowgt.request.polygons import _open_ring, check_polygon_rings
from shadowgt.request.surface import _Object


class Buildings(_Object):
    """Building footprints from a map (GeoJSON, WGS84 lon/lat), each extruded to its height.

    Polygon and MultiPolygon features; interior rings are courtyards. A
    feature's height is ``properties[height_property]`` (a number, or a string
    such as ``"12.5"``), else ``default_height_m``. Footprints are converted to
    the scene's east/north metres around the request's ``location`` (see
    :mod:`shadowgt.geo`), every polygon a prism with holes from ``base_z_m``.

    Attributes
    ----------
    type : "buildings"
    geojson : dict
        A GeoJSON (RFC 7946) FeatureCollection or Feature, positions
        ``[longitude, latitude]`` (or with a height, ignored) in WGS84 degrees.
        Each feature's geometry is a Polygon or MultiPolygon: the first ring of
        a polygon is its outline, the others its holes (courtyards), each
        closed (the first position repeated last) and simple. At most 5,000
        features, 10,000 polygons, 200,000 positions, 64 holes a polygon; the
        footprints must lie within ``MAX_SCENE_EXTENT_M`` of ``location``.
    height_property : str, default "height"
        The feature property that holds the height in metres: a number, or a
        string such as ``"12.5"`` or ``"12.5 m"``, in (1 µm, 1000].
    default_height_m : float, optional
        Height in metres of features without a usable height property; none:
        such a feature is an error that names it.
    base_z_m : float, default 0
        Height of the buildings' bottom faces in metres (ENU up).
    color : list of float, default [0.7, 0.7, 0.7]
        Linear RGB of every building, each channel in [0, 1].

    Notes
    -----
    With ``output.instances`` each feature is one instance id (all its
    polygons), named by its GeoJSON ``id`` or else ``properties.name``.
    """

    type: Literal["buildings"]
    geojson: dict[str, Any] = Field(description="a GeoJSON FeatureCollection or Feature (RFC 7946: WGS84 lon/lat)")
    height_property: str = Field(default="height", min_length=1, max_length=128,
                                 description="the feature property that holds the height in metres")
    default_height_m: Annotated[Number, Field(gt=limits.MIN_OBJECT_SIZE_M, le=limits.MAX_BUILDING_HEIGHT_M)] | None = Field(
        default=None, description="height of features without a usable height property; none: such a feature is an error")
    base_z_m: Number = Field(default=0.0, ge=-limits.MAX_SCENE_EXTENT_M, le=limits.MAX_SCENE_EXTENT_M)

    _polygons: list = PrivateAttr(default_factory=list)
    """(the polygon's GeoJSON loc, shell lon/lat (n, 2), holes [(k, 2)], height_m) of every polygon."""
    _polygon_feature: list = PrivateAttr(default_factory=list)
    """The feature index (in the GeoJSON's order) of every polygon; a feature's polygons are consecutive."""
    _feature_names: list = PrivateAttr(default_factory=list)
    """Every feature's GeoJSON ``id`` (else its ``properties.name``) as text, or None: data only."""
    _footprints: list | None = PrivateAttr(default=None)
    """The polygons in scene ENU: (loc, shell (n, 2), holes, height_m); set by the JobRequest."""

    @model_validator(mode="after")
    def _read_geojson(self) -> "Buildings":
        self._polygons, self._polygon_feature, self._feature_names = _geojson_polygons(
            self.geojson, self.height_property, self.default_height_m)
        return self

    @property
    def feature_count(self) -> int:
        """GeoJSON features (each with at least one polygon): one instance id each with ``output.instances``."""
        return len(self._feature_names)

    @property
    def feature_names(self) -> list:
        """Each feature's GeoJSON ``id`` (else ``properties.name``) as text, or None."""
        return list(self._feature_names)

    def feature_footprints(self) -> list[list]:
        """The polygons of each feature, in feature order: a list a feature of :meth:`footprints` entries."""
        out: list[list] = [[] for _ in self._feature_names]
        for f, fp in zip(self._polygon_feature, self.footprints()):
            out[f].append(fp)
        return out

    def place(self, location: "Location") -> None:
        """Convert the footprints to ENU metres around ``location`` (the JobRequest does it)."""
        import numpy as np
        from shadowgt.geo import lonlat_to_enu

        rings = [r for _, shell, holes, _ in self._polygons for r in [shell, *holes]]
        if not rings:
            self._footprints = []
            return
        flat = np.vstack(rings)
        enu = lonlat_to_enu(flat[:, 0], flat[:, 1], origin_latitude_deg=location.latitude_deg,
                            origin_longitude_deg=location.longitude_deg, origin_height_m=location.elevation_m)[:, :2]
        if not np.isfinite(enu).all() or np.abs(enu).max() > limits.MAX_SCENE_EXTENT_M:
            raise RequestFieldError(("geojson",), f"footprints must lie within {limits.MAX_SCENE_EXTENT_M:g} m of location")
        out, i = [], 0
        for loc, shell, holes, height in self._polygons:
            conv = []
            for r in [shell, *holes]:
                conv.append(enu[i:i + len(r)])
                i += len(r)
            # The map is smooth: a valid lon/lat polygon stays valid, but check what POV-Ray gets.
            check_polygon_rings([tuple(p) for p in conv[0]], [[tuple(p) for p in h] for h in conv[1:]], loc=loc)
            out.append((loc, conv[0], conv[1:], height))
        self._footprints = out

    def footprints(self) -> list:
        """Every polygon in scene ENU metres: (GeoJSON loc, shell (n, 2), holes [(k, 2)], height_m)."""
        if self._footprints is None:
            raise ValueError("buildings are placed by their JobRequest's location (Buildings.place)")
        return self._footprints


def _height_of(props, name: str) -> float | None:
    """A usable height in metres from a feature's properties, else None."""
    if not isinstance(props, dict):
        return None
    v = props.get(name)
    if isinstance(v, str):
        m = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]*)?|\.[0-9]+)\s*(?:m)?\s*", v)
        v = float(m.group(1)) if m else None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    try:
        v = float(v)
    except OverflowError:
        return None
    if not math.isfinite(v) or not limits.MIN_OBJECT_SIZE_M < v <= limits.MAX_BUILDING_HEIGHT_M:
        return None
    return v


def _ring_lonlat(ring, loc: tuple):
    import numpy as np

    if not isinstance(ring, list) or len(ring) < 4:
        raise RequestFieldError(loc, "a linear ring needs at least 4 positions (the first repeated last)")
    if len(ring) > limits.MAX_BUILDING_VERTICES:
        raise RequestFieldError(loc, f"the buildings have more than {limits.MAX_BUILDING_VERTICES} positions")
    pts = []
    for j, pos in enumerate(ring):
        if (not isinstance(pos, list) or not 2 <= len(pos) <= 3
                or any(isinstance(c, bool) or not isinstance(c, (int, float)) for c in pos)):
            raise RequestFieldError(loc + (j,), "a position is [longitude, latitude] or [longitude, latitude, height]")
        try:
            lon, lat = float(pos[0]), float(pos[1])
        except OverflowError:  # a JSON integer of 400 digits
            lon = lat = math.inf
        if not (math.isfinite(lon) and math.isfinite(lat) and -180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
            raise RequestFieldError(loc + (j,), "longitude must be in [-180, 180] and latitude in [-90, 90] degrees")
        pts.append((lon, lat))
    pts = _open_ring(pts)
    if len(set(pts)) != len(pts):
        raise RequestFieldError(loc, "a ring's positions must not repeat (but for the closing one)")
    return np.array(pts, dtype=float)


def _feature_name(feat: dict) -> str | None:
    """A feature's GeoJSON ``id`` (RFC 7946 §3.2: a string or a number), else a text ``properties.name``."""
    fid = feat.get("id")
    if isinstance(fid, str) or (isinstance(fid, (int, float)) and not isinstance(fid, bool)
                                and (not isinstance(fid, float) or math.isfinite(fid))):
        return str(fid)
    props = feat.get("properties")
    name = props.get("name") if isinstance(props, dict) else None
    return name if isinstance(name, str) else None


def _geojson_polygons(gj, height_property: str, default_height_m: float | None) -> tuple[list, list, list]:
    """Every polygon of a GeoJSON FeatureCollection or Feature, checked; see :class:`Buildings`.

    Returns the polygons, each polygon's feature index, and each feature's name (:func:`_feature_name`).
    """
    if not isinstance(gj, dict) or gj.get("type") not in ("FeatureCollection", "Feature"):
        raise RequestFieldError(("geojson", "type"), 'must be "FeatureCollection" or "Feature"')
    if gj["type"] == "Feature":
        features = [(("geojson",), gj)]
    else:
        feats = gj.get("features")
        if not isinstance(feats, list):
            raise RequestFieldError(("geojson", "features"), "must be a list of features")
        if len(feats) > limits.MAX_BUILDING_FEATURES:
            raise RequestFieldError(("geojson", "features"), f"at most {limits.MAX_BUILDING_FEATURES} features")
        features = [(("geojson", "features", k), f) for k, f in enumerate(feats)]
    out, feature_of, names, vertices = [], [], [], 0
    for loc, feat in features:
        if not isinstance(feat, dict) or feat.get("type") != "Feature":
            raise RequestFieldError(loc + ("type",), 'must be "Feature"')
        geom = feat.get("geometry")
        if not isinstance(geom, dict) or geom.get("type") not in ("Polygon", "MultiPolygon"):
            raise RequestFieldError(loc + ("geometry", "type"), 'building footprints must be "Polygon" or "MultiPolygon"')
        height = _height_of(feat.get("properties"), height_property)
        if height is None:
            height = default_height_m
        if height is None:
            raise RequestFieldError(
                loc + ("properties", height_property),
                f"needs a height in metres (a number in ({limits.MIN_OBJECT_SIZE_M:g}, {limits.MAX_BUILDING_HEIGHT_M:g}]), "
                "or give default_height_m")
        coords = geom.get("coordinates")
        cloc = loc + ("geometry", "coordinates")
        polys = [(cloc, coords)] if geom["type"] == "Polygon" else (
            [(cloc + (i,), p) for i, p in enumerate(coords)] if isinstance(coords, list) else None)
        if not polys:
            raise RequestFieldError(cloc, "must be a list of polygons" if polys is None else "has no polygon")
        for ploc, rings in polys:
            if not isinstance(rings, list) or not rings:
                raise RequestFieldError(ploc, "a polygon is a list of linear rings: the outline, then its holes")
            if len(rings) - 1 > limits.MAX_POLYGON_HOLES:
                raise RequestFieldError(ploc, f"at most {limits.MAX_POLYGON_HOLES} holes a polygon")
            arrays = [_ring_lonlat(r, ploc + (i,)) for i, r in enumerate(rings)]
            vertices += sum(len(a) for a in arrays)
            if vertices > limits.MAX_BUILDING_VERTICES:
                raise RequestFieldError(ploc, f"the buildings have more than {limits.MAX_BUILDING_VERTICES} positions")
            check_polygon_rings([tuple(p) for p in arrays[0]], [[tuple(p) for p in a] for a in arrays[1:]], loc=ploc)
            out.append((ploc, arrays[0], arrays[1:], height))
            feature_of.append(len(names))
            if len(out) > limits.MAX_BUILDING_POLYGONS:
                raise RequestFieldError(ploc, f"at most {limits.MAX_BUILDING_POLYGONS} polygons")
        names.append(_feature_name(feat))
    return out, feature_of, names
