"""Clear-sky daylight: how strong the sun and the sky are at each frame.

With ``scene.lighting.model: "clear_sky"`` the images are lit by the sun in
proportion to the direct normal irradiance (DNI) and by the sky in proportion
to the diffuse horizontal irradiance (DHI) of Ineichen and Perez's clear-sky
model [1]_ at the frame's time, place and altitude (through pvlib, with the
apparent solar zenith of the frame's SPA sun, Kasten and Young's air mass, the
Linke turbidity of the request or of pvlib's monthly climatology [2]_ at the
place, and the extraterrestrial irradiance of the day).

Exposure: one for the whole sequence, so the day's changes show. A white
horizontal surface in full sun reaches linear value 1 at the sequence's
brightest frame: ``k = 1 / max_i(DNI_i · sin(h_i) + DHI_i)`` with ``h`` the
apparent elevation; a frame's sun then has intensity ``k · DNI`` and its sky
ambient ``k · DHI``. On flat ground the lit-to-shadowed ratio in linear light is
``(DNI · sin h + DHI) / DHI``, whatever ``k``.

References
----------
.. [1] Ineichen, P. and Perez, R. (2002). A new airmass independent
   formulation for the Linke turbidity coefficient. Solar Energy 73(3), 151-157.
.. [2] Remund, J. et al. (2003). Worldwide Linke turbidity information.
   Proc. ISES Solar World Congress.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["clear_sky_ineichen", "sequence_exposure"]


def clear_sky_ineichen(times_utc, latitude_deg: float, longitude_deg: float, elevation_m: float,
                       apparent_zenith_deg, linke_turbidity: float | None = None) -> pd.DataFrame:
    """DNI, DHI and GHI of the Ineichen–Perez clear sky at each time.

    Parameters
    ----------
    times_utc : pandas.DatetimeIndex
        The frames' times (tz-aware).
    latitude_deg, longitude_deg : float
        The place, degrees (north and east positive).
    elevation_m : float
        Metres above sea level (the model's altitude; the air pressure for the
        absolute air mass comes from it).
    apparent_zenith_deg : array-like
        The sun's apparent (refracted) zenith angle at each time, degrees.
    linke_turbidity : float, optional
        Linke turbidity; None takes pvlib's monthly climatology at the place.

    Returns
    -------
    pandas.DataFrame
        Columns ``dni_w_m2``, ``dhi_w_m2``, ``ghi_w_m2`` (W/m², 0 with the sun down).
    """
    import pvlib

    times = pd.DatetimeIndex(times_utc)
    zen = pd.Series(np.asarray(apparent_zenith_deg, dtype=float), index=times)
    if len(times) == 0:
        return pd.DataFrame({"dni_w_m2": [], "dhi_w_m2": [], "ghi_w_m2": []}, index=times)
    if linke_turbidity is None:
        tl = pvlib.clearsky.lookup_linke_turbidity(times, latitude_deg, longitude_deg)
    else:
        tl = pd.Series(float(linke_turbidity), index=times)
    # The steps of pvlib.location.Location.get_clearsky(model="ineichen"), with our sun.
    am_rel = pvlib.atmosphere.get_relative_airmass(zen)
    am_abs = pvlib.atmosphere.get_absolute_airmass(am_rel, pvlib.atmosphere.alt2pres(elevation_m))
    dni_extra = pvlib.irradiance.get_extra_radiation(times)
    cs = pvlib.clearsky.ineichen(zen, am_abs, tl, altitude=elevation_m, dni_extra=dni_extra)
    cs = cs.fillna(0.0)
    return pd.DataFrame({"dni_w_m2": cs["dni"].to_numpy(), "dhi_w_m2": cs["dhi"].to_numpy(),
                         "ghi_w_m2": cs["ghi"].to_numpy()}, index=times)


def sequence_exposure(dni_w_m2, dhi_w_m2, apparent_elevation_deg) -> float:
    """The sequence's exposure ``k`` (per W/m²): a white horizontal sunlit surface is 1 at the brightest frame.

    Examples
    --------
    >>> sequence_exposure([800.0, 0.0], [100.0, 0.0], [30.0, -5.0])
    0.002
    """
    dni = np.asarray(dni_w_m2, float)
    dhi = np.asarray(dhi_w_m2, float)
    s = np.clip(np.sin(np.radians(np.asarray(apparent_elevation_deg, float))), 0.0, None)
    peak = float(np.max(dni * s + dhi)) if dni.size else 0.0
    return 1.0 / peak if peak > 0 else 0.0
