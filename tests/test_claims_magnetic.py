"""Claim: with ``location.north_reference: "magnetic"`` the declination is the World Magnetic Model's at the
place, date *and altitude* (CONTRACT.md ``north``; ``shadowgt.sun.wmm_declination_deg`` takes metres, the
model kilometres).

Every magnetic test elsewhere is at height 0, where metres and kilometres agree. Here the declination is
checked against NOAA's published test values at altitude, for each model pygeomag is given for the
dates (WMM2010, WMM2020, WMM2025), to their published rounding (0.01°):

* WMM2010: "WMM2010 Test Values", NOAA NGDC,
  https://www.ngdc.noaa.gov/geomag/WMM/data/WMM2010/WMM2010testvalues.pdf (heights 0 and 100 km).
* WMM2020: "WMM2020 Test Values", NOAA NCEI,
  https://www.ngdc.noaa.gov/geomag/WMM/data/WMM2020/WMM2020testvalues.pdf (100 km), and the test values
  of README-WMM-COEFS.txt in NOAA's WMM2020COF.zip (10 December 2019; HAE = height above the WGS-84
  ellipsoid, km), https://www.ncei.noaa.gov/products/world-magnetic-model.
* WMM2025: WMM2025_TEST_VALUES.txt, NOAA NCEI,
  https://www.ncei.noaa.gov/sites/default/files/2025-02/WMM2025_TEST_VALUES.txt (the rows of
  WMM2025testvalues.pdf; 0 and 100 km).

The models take the height above the ellipsoid; ``elevation_m`` is above sea level. The geoid lies
within about 100 m of the ellipsoid, which moves a declination by well under 0.001°.
"""

from __future__ import annotations

import numpy as np
import pytest

import shadowgt
from shadowgt.sun import wmm_declination_deg
from tests.conftest import make_request

PUBLISHED_ROUNDING_DEG = 0.005 + 1e-9

# (decimal year, height km, latitude, longitude (east, 0–360 as published), declination degrees east)
PUBLISHED = [
    # WMM2010testvalues.pdf, 100 km (at 0 km the same places give -6.13, 0.97, 70.21 and -5.21, 0.88, 70.04).
    (2010.0, 100, 80, 0, -6.57), (2010.0, 100, 0, 120, 0.94), (2010.0, 100, -80, 240, 69.62),
    (2012.5, 100, 80, 0, -5.63), (2012.5, 100, 0, 120, 0.86), (2012.5, 100, -80, 240, 69.45),
    # WMM2020testvalues.pdf, 100 km.
    (2020.0, 100, 80, 0, -1.70), (2020.0, 100, 0, 120, 0.16), (2020.0, 100, -80, 240, 68.78),
    (2022.5, 100, 80, 0, -0.41), (2022.5, 100, 0, 120, -0.05),
    # README-WMM-COEFS.txt of WMM2020COF.zip.
    (2020.0, 66, 14, 143, 0.12), (2020.0, 18, 0, 21, 1.05), (2020.5, 6, -36, -137, 20.16), (2020.5, 63, 26, 81, 0.43),
    # WMM2025_TEST_VALUES.txt: 0 and 100 km at the model's epoch (2025.0) and half-way (2027.5).
    (2025.0, 0, 80, 0, 1.28), (2025.0, 0, 0, 120, -0.16), (2025.0, 0, -80, 240, 68.78),
    (2025.0, 100, 80, 0, 0.85), (2025.0, 100, 0, 120, -0.15), (2025.0, 100, -80, 240, 68.21),
    (2027.5, 0, 80, 0, 2.59), (2027.5, 0, 0, 120, -0.24), (2027.5, 0, -80, 240, 68.49),
    (2027.5, 100, 80, 0, 2.16), (2027.5, 100, 0, 120, -0.23), (2027.5, 100, -80, 240, 67.93),
]


def east(lon_deg: float) -> float:
    return lon_deg - 360.0 if lon_deg > 180.0 else lon_deg


@pytest.mark.parametrize("year, height_km, lat_deg, lon_deg, published_deg", PUBLISHED)
def test_declination_at_altitude_is_the_published_wmm_value(year, height_km, lat_deg, lon_deg, published_deg):
    got = wmm_declination_deg(np.array([year]), lat_deg, east(lon_deg), elevation_m=height_km * 1000.0)[0]
    assert abs(got - published_deg) <= PUBLISHED_ROUNDING_DEG, (
        f"{year}, {height_km} km, ({lat_deg}, {lon_deg}): {got:.4f}°, NOAA publishes {published_deg}°")


def test_the_request_s_elevation_reaches_the_model_in_kilometres():
    """Through a request and ``shadowgt.sun_table``: WMM2020 at 2020.5 (2 July 2020, 00:00 UTC; 2020 has 366
    days), 6 km up at (-36°, -137°), NOAA's 20.16° east. The same height taken as 6,000 km gives 16.87°."""
    req = shadowgt.JobRequest.model_validate(make_request(
        location={"latitude_deg": -36.0, "longitude_deg": -137.0, "elevation_m": 6000.0, "timezone": "Etc/UTC",
                  "north_reference": "magnetic"},
        time={"start": "2020-07-02T00:00:00Z", "end": "2020-07-02T00:00:00Z", "step_s": 60}))
    table = shadowgt.sun_table(req)
    assert len(table) == 1
    assert abs(float(table["magnetic_declination_deg"].iloc[0]) - 20.16) <= PUBLISHED_ROUNDING_DEG
    # The scene's azimuth is the sun's turned by that declination.
    turned = (table["sun_azimuth_deg"] - table["magnetic_declination_deg"]) % 360.0
    np.testing.assert_allclose(table["sun_azimuth_scene_deg"], turned, atol=1e-6)

