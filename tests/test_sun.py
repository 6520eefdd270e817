"""The sun against published reference values."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from shadowgt.sun import spa_sun_position, sun_direction_enu, wmm_declination_deg

# Reda & Andreas (2004), NREL/TP-560-34302, Table A4.1 and section A5: 17 October 2003,
# 12:30:30 local time (UTC-7), Golden, Colorado.
SPA_REFERENCE = {
    "time": pd.DatetimeIndex(["2003-10-17 12:30:30-07:00"]),
    "latitude_deg": 39.742476,
    "longitude_deg": -105.1786,
    "elevation_m": 1830.14,
    "pressure_pa": 82000.0,
    "temperature_c": 11.0,
    "delta_t_s": 67.0,
    "atmos_refract_deg": 0.5667,
    "topocentric_zenith_deg": 50.11162,
    "topocentric_azimuth_deg": 194.340241,
}


def test_spa_published_reference_case():
    r = SPA_REFERENCE
    sun = spa_sun_position(r["time"], r["latitude_deg"], r["longitude_deg"], r["elevation_m"],
                           pressure_pa=r["pressure_pa"], temperature_c=r["temperature_c"],
                           delta_t_s=r["delta_t_s"], atmos_refract_deg=r["atmos_refract_deg"])
    # The published zenith is corrected for refraction: 90 - apparent elevation.
    assert 90.0 - sun.apparent_elevation_deg[0] == pytest.approx(r["topocentric_zenith_deg"], abs=1e-5)
    assert sun.azimuth_deg[0] == pytest.approx(r["topocentric_azimuth_deg"], abs=1e-5)
    assert sun.elevation_deg[0] < sun.apparent_elevation_deg[0]


def test_sun_vector_convention():
    # Azimuth clockwise from north; the vector keeps cos(el) (the paper drops it).
    v = sun_direction_enu(np.array([0.0, 90.0, 180.0, 270.0, 45.0]), np.array([0.0, 0.0, 30.0, 60.0, 90.0]))
    np.testing.assert_allclose(v[0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(v[1], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(v[2], [0, -np.cos(np.radians(30)), 0.5], atol=1e-12)
    np.testing.assert_allclose(v[3], [-0.5, 0, np.sin(np.radians(60))], atol=1e-12)
    np.testing.assert_allclose(v[4], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0)


def test_wmm_declination_reference():
    # WMM2010 report's test values (2010.0, height 0 km): lat 80, lon 0 -> D = -6.13 deg;
    # lat -80, lon 240 -> D = 70.21 deg.
    d = wmm_declination_deg(np.array([2010.0, 2010.0]), 80.0, 0.0, 0.0)
    assert d[0] == pytest.approx(-6.13, abs=0.01)
    d = wmm_declination_deg(np.array([2010.0]), -80.0, -120.0, 0.0)
    assert d[0] == pytest.approx(70.21, abs=0.01)


def test_wmm_outside_models_is_a_clear_error():
    with pytest.raises(ValueError, match="World Magnetic Model covers"):
        wmm_declination_deg(np.array([2005.0]), 20.0, -100.0)
