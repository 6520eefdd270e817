"""Frame planning: UTC stepping, DST days, daily windows, polar day and night."""

from __future__ import annotations


import numpy as np
import pytest

from shadowgt.request import JobRequest
from tests.conftest import make_request
from shadowgt.plan import plan_frames


def plan_for(**time_and_location):
    loc = time_and_location.pop("location", None)
    req = make_request(time=time_and_location, **({"location": loc} if loc else {}))
    return plan_frames(JobRequest.model_validate(req))


def test_dst_day_has_25_hourly_frames():
    # Mexico City left DST on 2011-10-30 at 02:00: that local day lasts 25 hours.
    p = plan_for(start="2011-10-30T00:00:00", end="2011-10-30T23:00:00", step_s=3600)
    assert len(p) == 25
    steps = np.diff(p.times_utc.asi8) / 1e9
    assert (steps == 3600).all()
    local = [t.isoformat() for t in p.times_local]
    assert local.count("2011-10-30T01:00:00-05:00") == 1 and local.count("2011-10-30T01:00:00-06:00") == 1
    assert p.row(0)["time_utc"] == "2011-10-30T05:00:00Z"
    assert p.row(24)["time_local"] == "2011-10-30T23:00:00-06:00"


def test_spring_forward_day_has_23_hourly_frames():
    p = plan_for(start="2011-04-03T00:00:00", end="2011-04-03T23:00:00", step_s=3600)
    assert len(p) == 23


def test_offset_times_are_honoured():
    p = plan_for(start="2012-06-23T20:00:00Z", end="2012-06-23T21:00:00+00:00", step_s=1800)
    assert [r["time_utc"] for r in map(p.row, range(len(p)))] == [
        "2012-06-23T20:00:00Z", "2012-06-23T20:30:00Z", "2012-06-23T21:00:00Z"]
    assert p.row(0)["time_local"] == "2012-06-23T15:00:00-05:00"


def test_daily_window_start_inclusive_end_exclusive():
    # The paper's urban week: 7 days x 10:00-17:00 every 10 s = 17,640 frames.
    p = plan_for(start="2011-10-27T00:00:00", end="2011-11-02T23:59:59", step_s=10, daily_window=["10:00", "17:00"])
    assert len(p) == 17_640
    hours = p.times_local.hour
    assert hours.min() == 10 and hours.max() == 16


def test_daily_window_wrapping_midnight():
    p = plan_for(start="2012-06-23T00:00:00", end="2012-06-23T23:00:00", step_s=3600, daily_window=["22:00", "02:00"])
    assert list(p.times_local.hour) == [0, 1, 22, 23]


LONGYEARBYEN = {"latitude_deg": 78.22, "longitude_deg": 15.65, "elevation_m": 10, "timezone": "Arctic/Longyearbyen"}


def test_polar_night_is_a_clean_empty_result():
    p = plan_for(location=LONGYEARBYEN, start="2021-12-21T00:00:00", end="2021-12-21T23:00:00", step_s=3600,
                 skip_night=True)
    assert len(p) == 0
    p = plan_for(location=LONGYEARBYEN, start="2021-12-21T00:00:00", end="2021-12-21T23:00:00", step_s=3600)
    assert len(p) == 24 and not p.sun_up.any()


def test_polar_day_keeps_every_frame():
    p = plan_for(location=LONGYEARBYEN, start="2021-06-21T00:00:00", end="2021-06-21T23:00:00", step_s=3600,
                 skip_night=True)
    assert len(p) == 24 and p.sun_up.all()
    # The midnight sun stands low in the north.
    midnight = p.row(0)
    assert midnight["sun_apparent_elevation_deg"] < 15
    assert min(midnight["sun_azimuth_deg"], 360 - midnight["sun_azimuth_deg"]) < 20


def test_skip_night_uses_apparent_elevation():
    p = plan_for(start="2012-06-23T05:00:00", end="2012-06-23T21:00:00", step_s=60, skip_night=True)
    assert (p.sun_apparent_elevation_deg > 0).all()
    # Refraction lifts the sun (~0.4 deg here, ~2 min of its motion): the first frames kept
    # at dawn and the last at dusk have it geometrically below the horizon.
    assert (p.sun_elevation_deg < 0).sum() >= 2
    morning = p.times_local.hour < 12
    assert p.sun_elevation_deg[morning][0] < 0 and p.sun_elevation_deg[~morning][-1] < 0


def test_planning_60000_frames_is_one_vectorised_sun_call(monkeypatch):
    """Planning is vectorised: one SPA call for every frame at once, never one a frame (speed itself is
    measured by the benchmark, not by a timed test)."""
    import shadowgt.plan as plan_module

    calls = []
    real = plan_module.spa_sun_position

    def counting(times, *args, **kwargs):
        calls.append(len(times))
        return real(times, *args, **kwargs)

    monkeypatch.setattr(plan_module, "spa_sun_position", counting)
    req = JobRequest.model_validate(make_request(time={"start": "2012-01-01T00:00:00", "end": "2012-12-31T23:59:00",
                                                       "step_s": 60, "daily_window": ["07:00", "09:44"]}))
    p = plan_frames(req)
    assert len(p) == 366 * 164 == 60_024
    assert calls == [60_024]


@pytest.mark.parametrize("place, start", [
    ({"latitude_deg": 19.33, "longitude_deg": -99.18, "elevation_m": 2268, "timezone": "America/Mexico_City"}, "2012-03-01"),
    ({"latitude_deg": 60.17, "longitude_deg": 24.94, "elevation_m": 10, "timezone": "Europe/Helsinki"}, "2012-12-01"),
    (LONGYEARBYEN, "2021-04-10"),  # the last sunsets before the midnight sun: the sun grazes the horizon
    ({"latitude_deg": -33.87, "longitude_deg": 151.21, "elevation_m": 20, "timezone": "Australia/Sydney",
      "temperature_c": -10.0}, "2012-06-10"),
])
def test_skip_night_instants_are_the_frames_the_full_plan_keeps(place, start):
    """``daylight_instants`` (coarse SPA grid, exact SPA near the horizon) keeps exactly the frames whose own
    SPA apparent elevation is above 0, over three weeks at 30 s steps."""
    from datetime import date, timedelta

    from shadowgt.timeline import daylight_instants

    end = (date.fromisoformat(start) + timedelta(days=21)).isoformat()
    req = JobRequest.model_validate(make_request(location=place, time={
        "start": f"{start}T00:00:00", "end": f"{end}T00:00:00", "step_s": 30, "skip_night": True}))
    full = plan_frames(req)
    fast = daylight_instants(req)
    assert len(full) > 1000 and len(fast) == len(full)
    assert (fast.asi8 == full.times_utc.asi8).all()


# WMM2010 report (NOAA/BGS 2010), test values at 2012.5, height 0: declination, degrees east.
WMM2010_TEST_VALUES_2012_5 = [(80.0, 0.0, -5.21), (-80.0, -120.0, 70.04)]


@pytest.mark.parametrize("lat_deg, lon_deg, published_decl_deg", WMM2010_TEST_VALUES_2012_5)
def test_magnetic_north_turns_the_scene_azimuth(lat_deg, lon_deg, published_decl_deg):
    """The planned declination is the published WMM value, and the scene's sun vector is the
    true one seen in axes turned so that +y points to magnetic north (dot products with the
    turned axes, not the planner's own ``azimuth - declination``)."""
    from tests.analytic import sun_vector

    loc = {"latitude_deg": lat_deg, "longitude_deg": lon_deg, "elevation_m": 0, "timezone": "Etc/UTC"}
    # 2012.5 is 2 July 2012, 00:00 UTC (2012 has 366 days); three frames an hour apart.
    times = dict(start="2012-07-02T00:00:00Z", end="2012-07-02T02:00:00Z", step_s=3600)
    magnetic = plan_for(location={**loc, "north_reference": "magnetic"}, **times)
    true = plan_for(location={**loc, "north_reference": "true"}, **times)
    np.testing.assert_allclose(magnetic.magnetic_declination_deg, published_decl_deg, atol=0.01)
    np.testing.assert_array_equal(true.magnetic_declination_deg, 0.0)
    np.testing.assert_allclose(magnetic.sun_azimuth_deg, true.sun_azimuth_deg)  # the sun itself is where it was
    d = np.radians(published_decl_deg)
    east_s = np.array([np.cos(d), -np.sin(d), 0.0])  # the scene's axes in true ENU
    north_s = np.array([np.sin(d), np.cos(d), 0.0])  # magnetic north, d east of true north
    for i in range(len(true)):
        v = sun_vector(true.sun_azimuth_deg[i], true.sun_apparent_elevation_deg[i])
        expected = [v @ east_s, v @ north_s, v[2]]
        np.testing.assert_allclose(magnetic.sun_direction_enu[i], expected, atol=3e-4)  # 0.01 deg
        np.testing.assert_allclose(true.sun_direction_enu[i], v, atol=1e-12)
