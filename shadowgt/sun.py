"""Where the sun is: NREL SPA through pvlib, the sun vector, magnetic declination.

References
----------
.. [1] I. Reda and A. Andreas, "Solar position algorithm for solar radiation
   applications", Solar Energy 76(5), 577-589, 2004.
.. [2] NOAA NCEI and BGS, "The US/UK World Magnetic Model", through pygeomag.
"""

from __future__ import annotations

import importlib.util
import sys
import threading
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pandas as pd

from shadowgt.settings import DEFAULT_TEMPERATURE_C

_pvlib_lock = threading.Lock()

# pygeomag ships one coefficient file per five-year WMM epoch.
_WMM_FILES = {
    2010: "wmm/WMM_2010.COF",
    2015: "wmm/WMM_2015v2.COF",
    2020: "wmm/WMM_2020.COF",
    2025: "wmm/WMM_2025.COF",
}


@dataclass(frozen=True)
class SunPositions:
    """Sun angles for a series of instants; every array has shape ``(N,)``."""

    azimuth_deg: np.ndarray
    """Clockwise from true north (0 = N, 90 = E)."""
    elevation_deg: np.ndarray
    """Geometric (true) elevation above the horizon, no refraction."""
    apparent_elevation_deg: np.ndarray
    """Elevation corrected for atmospheric refraction: what lights the scene."""


def spa_sun_position(
    times_utc: pd.DatetimeIndex,
    latitude_deg: float,
    longitude_deg: float,
    elevation_m: float = 0.0,
    *,
    pressure_pa: float | None = None,
    temperature_c: float | None = None,
    delta_t_s: float | None = None,
    atmos_refract_deg: float = 0.5667,
) -> SunPositions:
    """Sun position by the NREL Solar Position Algorithm [1]_ (pvlib ``spa_python``).

    Parameters
    ----------
    times_utc : pandas.DatetimeIndex
        Instants, tz-aware (any zone) or naive UTC.
    latitude_deg : float
        Degrees, north-positive.
    longitude_deg : float
        Degrees, east-positive.
    elevation_m : float
        Metres above sea level.
    pressure_pa : float, optional
        Air pressure in Pa; default ``pvlib.atmosphere.alt2pres(elevation_m)``.
    temperature_c : float, optional
        Air temperature in °C; default 12 °C.
    delta_t_s : float, optional
        TT − UT1 in seconds; default pvlib's estimate for each instant.
    atmos_refract_deg : float
        Refraction of the sun's centre at the horizon, degrees.

    Returns
    -------
    SunPositions
    """
    if times_utc.tz is None:
        times_utc = times_utc.tz_localize("UTC")
    spa = _pvlib_module("spa")
    if pressure_pa is None:
        pressure_pa = float(_pvlib_module("atmosphere").alt2pres(elevation_m))
    if temperature_c is None:
        temperature_c = DEFAULT_TEMPERATURE_C
    if len(times_utc) == 0:
        empty = np.zeros(0)
        return SunPositions(empty, empty.copy(), empty.copy())
    if delta_t_s is None:
        # pvlib's own estimate, from numpy arrays: given the DatetimeIndex, its hundreds of
        # element-wise pandas operations cost more than the whole SPA for a few thousand instants.
        delta_t_s = spa.calculate_deltat(times_utc.year.to_numpy(), times_utc.month.to_numpy())
    if spa.USE_NUMBA:
        # PVLIB_USE_NUMBA compiled the module: spa_python(how="numpy") reloads it without numba.
        import pvlib

        df = pvlib.solarposition.spa_python(
            times_utc, latitude_deg, longitude_deg, altitude=elevation_m, pressure=pressure_pa,
            temperature=temperature_c, delta_t=delta_t_s, atmos_refract=atmos_refract_deg, how="numpy")
        return SunPositions(azimuth_deg=df["azimuth"].to_numpy(dtype=float),
                            elevation_deg=df["elevation"].to_numpy(dtype=float),
                            apparent_elevation_deg=df["apparent_elevation"].to_numpy(dtype=float))
    # What pvlib.solarposition.spa_python(how="numpy") does, step for step (the same numbers,
    # tests/test_startup.py): Unix seconds as it computes them, pressure in millibars.
    epoch = pd.Timestamp("1970-01-01", tz="UTC").tz_convert(times_utc.tz)
    unixtime = np.array((times_utc - epoch) / pd.Timedelta("1s"))
    _, _, app_elevation, elevation, azimuth, _ = spa.solar_position(
        unixtime, latitude_deg, longitude_deg, elevation_m, pressure_pa / 100, temperature_c, delta_t_s,
        atmos_refract_deg or 0.5667, 4)
    return SunPositions(
        azimuth_deg=np.asarray(azimuth, dtype=float),
        elevation_deg=np.asarray(elevation, dtype=float),
        apparent_elevation_deg=np.asarray(app_elevation, dtype=float),
    )


def _pvlib_module(name: str):
    """``pvlib.<name>`` (``spa``, ``atmosphere``: numpy and pandas alone) without running pvlib's
    package ``__init__``, which imports every pvlib model and scipy: most of a second of every
    command line start and of every worker's, for two functions.

    Loaded from pvlib's own file under a private name (``shadowgt._pvlib.<name>``), so it never
    stands in for, or races with, a real ``import pvlib``; once pvlib is imported, its module is used.
    """
    real = sys.modules.get(f"pvlib.{name}")
    if real is not None:
        return real
    private = f"shadowgt._pvlib.{name}"
    with _pvlib_lock:
        mod = sys.modules.get(private)
        if mod is not None:
            return mod
        pkg = importlib.util.find_spec("pvlib")  # finds the package without running it
        spec = importlib.util.spec_from_file_location(
            private, f"{pkg.submodule_search_locations[0]}/{name}.py") if pkg and pkg.submodule_search_locations else None
        if spec is None:
            return importlib.import_module(f"pvlib.{name}")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        sys.modules[private] = mod
        return mod


def sun_direction_enu(azimuth_deg, elevation_deg) -> np.ndarray:
    """Unit vectors towards the sun in ENU, shape ``(..., 3)``.

    ``(sin az cos el, cos az cos el, sin el)`` with the azimuth clockwise from
    the scene's north (+y). The paper's decomposition leaves out ``cos el``.

    >>> np.round(sun_direction_enu(90.0, 0.0), 12)
    array([1., 0., 0.])
    """
    az = np.radians(np.asarray(azimuth_deg, dtype=float))
    el = np.radians(np.asarray(elevation_deg, dtype=float))
    return np.stack([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)], axis=-1)


def magnetic_model_years() -> tuple[float, float]:
    """First and last decimal year the shipped World Magnetic Models cover."""
    first = min(_WMM_FILES)
    return float(first), float(max(_WMM_FILES) + 5)


@lru_cache(maxsize=8)
def _geomag(epoch: int):
    from pygeomag import GeoMag

    return GeoMag(coefficients_file=_WMM_FILES[epoch])


def wmm_declination_deg(
    decimal_years: np.ndarray, latitude_deg: float, longitude_deg: float, elevation_m: float = 0.0
) -> np.ndarray:
    """Magnetic declination by the World Magnetic Model [2]_, degrees east-positive.

    Magnetic north lies ``D`` degrees clockwise (east) of true north. Each date
    uses the model epoch that covers it; dates outside every epoch raise
    ``ValueError``. Shape ``(N,)`` in, ``(N,)`` out; one model call per distinct
    day, since declination changes by a few arc-minutes a year.
    """
    years = np.asarray(decimal_years, dtype=float)
    lo, hi = magnetic_model_years()
    if years.size and (years.min() < lo or years.max() >= hi):
        raise ValueError(f"the World Magnetic Model covers {lo:.0f}–{hi:.0f}; dates outside it have no declination")
    # The model is the one whose epoch covers the date itself; the date is then snapped to a day
    # within that model's five years (a day grid in decimal years does not start on 1 January:
    # 2025.0 snapped alone would be 2024.9993, WMM2020's).
    epochs = np.array(sorted(_WMM_FILES), dtype=float)
    epoch = epochs[np.searchsorted(epochs, years, side="right") - 1] if years.size else years
    days = np.clip(np.round(years * 365.25) / 365.25, epoch, np.nextafter(epoch + 5.0, epoch))
    uniq, inverse = np.unique(np.stack([epoch, days], axis=-1).reshape(-1, 2), axis=0, return_inverse=True)
    out = np.empty(len(uniq))
    for i, (e, y) in enumerate(uniq):
        res = _geomag(int(e)).calculate(
            glat=latitude_deg, glon=longitude_deg, alt=elevation_m / 1000.0, time=float(y), allow_date_outside_lifespan=False
        )
        out[i] = res.d
    return out[inverse.ravel()].reshape(years.shape)


def decimal_year(times_utc: pd.DatetimeIndex) -> np.ndarray:
    """Decimal years of the instants, as the WMM takes them."""
    t = times_utc.tz_convert("UTC") if times_utc.tz is not None else times_utc
    year = t.year.to_numpy()
    start = pd.to_datetime({"year": year, "month": 1, "day": 1}).to_numpy()
    nxt = pd.to_datetime({"year": year + 1, "month": 1, "day": 1}).to_numpy()
    now = t.tz_localize(None).to_numpy()
    return year + (now - start) / (nxt - start)
