"""Map coordinates → the scene's east/north metres: WGS84 longitude/latitude to local ENU.

GeoJSON (RFC 7946) gives positions as WGS84 longitude and latitude in
degrees. The scene's axes are a local topocentric frame (x east, y north,
z up) whose origin is the request's ``location``: its latitude, longitude and
``elevation_m``, the latter taken as the ellipsoidal height. The conversion is
PROJ's geodetic → geocentric (``cart``) → ``topocentric`` pipeline, through
pyproj; positions are placed at the origin's ellipsoidal height, so their
``up`` component is the Earth's curvature drop (about −0.31 m at 2 km) and
only east and north are used for footprints.
"""

from __future__ import annotations

import threading

import numpy as np

_local = threading.local()


def _transformer(latitude_deg: float, longitude_deg: float, height_m: float):
    # A pyproj Transformer must not be shared between threads (the API validates in a thread pool).
    cache = _local.__dict__.setdefault("transformers", {})
    key = (latitude_deg, longitude_deg, height_m)
    if key not in cache:
        if len(cache) > 16:
            cache.clear()
        cache[key] = _make_transformer(*key)
    return cache[key]


def _make_transformer(latitude_deg: float, longitude_deg: float, height_m: float):
    from pyproj import Transformer

    pipeline = ("+proj=pipeline +step +proj=cart +ellps=WGS84 "
                f"+step +proj=topocentric +ellps=WGS84 +lat_0={latitude_deg!r} +lon_0={longitude_deg!r} "
                f"+h_0={height_m!r}")
    return Transformer.from_pipeline(pipeline)


def lonlat_to_enu(lon_deg, lat_deg, *, origin_latitude_deg: float, origin_longitude_deg: float,
                  origin_height_m: float = 0.0, height_m=None) -> np.ndarray:
    """WGS84 positions → local east, north, up metres around an origin.

    Parameters
    ----------
    lon_deg, lat_deg : array_like
        Longitude and latitude of the positions, degrees (east- and north-positive).
    origin_latitude_deg, origin_longitude_deg : float
        The ENU origin (the request's ``location``), degrees.
    origin_height_m : float, default 0
        The origin's ellipsoidal height, metres.
    height_m : array_like, optional
        The positions' ellipsoidal heights, metres; default the origin's.

    Returns
    -------
    numpy.ndarray
        Shape ``(..., 3)``: east, north, up in metres.
    """
    lon = np.asarray(lon_deg, dtype=float)
    lat = np.asarray(lat_deg, dtype=float)
    h = np.full(lon.shape, float(origin_height_m)) if height_m is None else np.asarray(height_m, dtype=float)
    tf = _transformer(float(origin_latitude_deg), float(origin_longitude_deg), float(origin_height_m))
    e, n, u = tf.transform(lon.ravel(), lat.ravel(), h.ravel())
    return np.stack([np.asarray(e), np.asarray(n), np.asarray(u)], axis=-1).reshape(lon.shape + (3,))
