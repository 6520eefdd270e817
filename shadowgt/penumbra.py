"""The sun's penumbra: how much of the solar disc a cast shadow hides at each pixel.

The sun is a disc of angular radius ``r = asin(R_sun / d)`` (about 0.2666° at
1 AU), with ``d`` the frame's Earth–Sun distance from NREL's SPA
(:func:`pvlib.solarposition.nrel_earthsun_distance`). The disc is taken as
uniformly bright (no limb darkening) and sampled at ``N`` directions: two
thirds spread evenly over its area (a sunflower, Vogel's spiral [1]_), which
give the hidden fraction as their share in a cast shadow, and one third evenly
on its rim, which weigh nothing in the fraction but bound the umbra and the
fully lit set (a pixel is 0 only when no sample is shadowed, 255 only when all
are). Each sample is an exact cast-shadow mask pass with a parallel sun along
that direction. The binary mask stays the disc centre's.

References
----------
.. [1] Vogel, H. (1979). A better way to construct the sunflower head.
   Mathematical Biosciences 44(3-4), 179-189.
.. [2] Reda, I. and Andreas, A. (2004). Solar position algorithm for solar
   radiation applications. Solar Energy 76(5), 577-589.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

SUN_RADIUS_KM = 695_700.0
"""Nominal solar radius (IAU 2015 Resolution B3)."""
ASTRONOMICAL_UNIT_KM = 149_597_870.7
"""IAU 2012 Resolution B2."""
DEFAULT_SAMPLES = 96
"""Disc samples a frame (``output.penumbra_samples``); the benchmark measures the error against N → ∞."""
GOLDEN_ANGLE_RAD = math.pi * (3.0 - math.sqrt(5.0))

__all__ = ["solar_disc_radius_deg", "sunflower_disc_offsets", "disc_samples", "disc_sample_directions",
           "penumbra_png_values",
           "SUN_RADIUS_KM", "DEFAULT_SAMPLES"]


def solar_disc_radius_deg(times_utc) -> np.ndarray:
    """Angular radius of the solar disc seen from the Earth at each time.

    Parameters
    ----------
    times_utc : pandas.DatetimeIndex or array-like of datetimes
        The frames' times (tz-aware UTC, or naive UTC).

    Returns
    -------
    numpy.ndarray
        Angular radius, degrees: ``asin(SUN_RADIUS_KM / d)`` with ``d`` the
        Earth–Sun distance from SPA, in km.

    Examples
    --------
    >>> r = solar_disc_radius_deg(pd.DatetimeIndex(["2024-01-03T00:00Z", "2024-07-05T00:00Z"]))
    >>> [round(float(x), 4) for x in r]   # perihelion, aphelion
    [0.271, 0.2621]
    """
    import pvlib

    idx = pd.DatetimeIndex(times_utc)
    if idx.tz is None:
        idx = idx.tz_localize("UTC")
    d_au = np.asarray(pvlib.solarposition.nrel_earthsun_distance(idx), dtype=float)
    return np.degrees(np.arcsin(SUN_RADIUS_KM / (d_au * ASTRONOMICAL_UNIT_KM)))


def sunflower_disc_offsets(n: int) -> np.ndarray:
    """``n`` points spread evenly over the unit disc (equal area each), shape ``(n, 2)``.

    Point k lies at radius ``sqrt((k + 0.5) / n)`` and angle ``k`` golden angles.

    Examples
    --------
    >>> p = sunflower_disc_offsets(4)
    >>> np.round(np.hypot(p[:, 0], p[:, 1]) ** 2, 6).tolist()
    [0.125, 0.375, 0.625, 0.875]
    """
    if n < 1:
        raise ValueError("n must be at least 1")
    k = np.arange(n, dtype=float)
    rho = np.sqrt((k + 0.5) / n)
    theta = k * GOLDEN_ANGLE_RAD
    return np.stack([rho * np.cos(theta), rho * np.sin(theta)], axis=-1)


def disc_samples(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``n`` sample points on the unit disc and their weights in the hidden fraction.

    ``n // 3`` (at least 4) points lie evenly on the rim with weight 0; the
    others are a sunflower (:func:`sunflower_disc_offsets`) sharing weight 1.

    Returns
    -------
    offsets : numpy.ndarray, shape (n, 2)
    weights : numpy.ndarray, shape (n,)

    Examples
    --------
    >>> off, w = disc_samples(12)
    >>> int((np.hypot(off[:, 0], off[:, 1]) > 1 - 1e-12).sum()), float(w.sum()), float(w[-1])
    (4, 1.0, 0.0)
    """
    rim = max(4, n // 3)
    inner = n - rim
    if inner < 1:
        raise ValueError("n must be at least 5")
    phi = 2 * math.pi * np.arange(rim) / rim
    offsets = np.concatenate([sunflower_disc_offsets(inner), np.stack([np.cos(phi), np.sin(phi)], axis=-1)])
    weights = np.concatenate([np.full(inner, 1.0 / inner), np.zeros(rim)])
    return offsets, weights


def disc_sample_directions(sun_enu: np.ndarray, radius_deg: float, n: int) -> np.ndarray:
    """Unit directions to ``n`` points of the solar disc around the centre ``sun_enu``.

    Parameters
    ----------
    sun_enu : numpy.ndarray, shape (3,)
        Unit vector to the disc centre, east-north-up.
    radius_deg : float
        The disc's angular radius, degrees.
    n : int
        Samples.

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        Unit vectors at angular distance ``radius · rho_k`` from the centre
        (the points of :func:`disc_samples`), exactly.
    """
    s = np.asarray(sun_enu, dtype=float)
    s = s / np.linalg.norm(s)
    # Any unit vector not parallel to s spans the disc's plane with it.
    helper = np.array([0.0, 0.0, 1.0]) if abs(s[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(helper, s)
    u /= np.linalg.norm(u)
    v = np.cross(s, u)
    off, _ = disc_samples(n)
    ang = math.radians(radius_deg) * np.hypot(off[:, 0], off[:, 1])
    phi = np.arctan2(off[:, 1], off[:, 0])
    d = (np.cos(ang)[:, None] * s + np.sin(ang)[:, None] * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def penumbra_png_values(hidden_fraction: np.ndarray, hidden_samples: np.ndarray, n: int) -> np.ndarray:
    """``255 ×`` the hidden fraction, rounded: 0 fully lit, 255 umbra; uint8.

    Parameters
    ----------
    hidden_fraction : numpy.ndarray
        The weighted share of the disc hidden, in [0, 1].
    hidden_samples : numpy.ndarray
        How many of the ``n`` samples (rim ones included) are hidden.
    n : int
        Samples a frame.

    Only a pixel where no sample is hidden is 0, and only one where every
    sample is hidden is 255, so the PNG's 0 and 255 are the fully lit set and
    the umbra, whatever the rounding.

    Examples
    --------
    >>> penumbra_png_values(np.array([[0.0, 0.001], [0.5, 1.0]]), np.array([[1, 1], [5, 9]]), 10).tolist()
    [[1, 1], [128, 254]]
    """
    f = np.clip(np.asarray(hidden_fraction, dtype=float), 0.0, 1.0)
    k = np.asarray(hidden_samples)
    v = np.rint(255.0 * f)
    v = np.where(k > 0, np.maximum(v, 1), 0)
    v = np.where(k >= n, 255, np.minimum(v, 254))
    return v.astype(np.uint8)
