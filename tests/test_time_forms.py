"""The three forms of ``time`` (a range, instants, footage) and ``clock_offset_s`` on each.

An ``instants`` job renders what a range job renders at the same instants; ``clock_offset_s``
moves the sun by exactly that many seconds; errors name the field under ``time`` without
pydantic's union members; the schema shows the three forms.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from pydantic import ValidationError

import shadowgt
from shadowgt.mask import read_mask_png
from shadowgt.request import JobRequest, TimeFootage, TimeInstants, TimeRange, format_validation_errors
from shadowgt.plan import footage_frames, plan_frames, plan_sun
from shadowgt.store import FileKind, FrameStore
from tests.conftest import make_request

pytestmark = pytest.mark.timeout(300)

RANGE = {"start": "2012-06-23T15:00:00", "end": "2012-06-23T17:00:00", "step_s": 3600}
"""Three frames: 15:00, 16:00 and 17:00 local (UTC-5), i.e. 20:00, 21:00, 22:00 UTC."""


def with_time(time) -> dict:
    """The base request with ``time`` replaced (make_request would merge the dicts)."""
    d = make_request()
    d["time"] = time
    return d


def lines_of(d: dict) -> list[str]:
    with pytest.raises(ValidationError) as e:
        JobRequest.model_validate(d)
    return format_validation_errors(e.value)


# --- the forms ---------------------------------------------------------------------------

def test_the_form_is_chosen_by_its_keys():
    assert isinstance(JobRequest.model_validate(with_time(RANGE)).time, TimeRange)
    assert isinstance(JobRequest.model_validate(with_time({"instants": ["2012-06-23T15:00:00"]})).time,
                      TimeInstants)
    assert isinstance(JobRequest.model_validate(with_time({"footage": "a" * 32})).time, TimeFootage)


def test_instants_are_sorted_and_kept_once_with_a_warning():
    # Three spellings of 20:00 UTC, one of 20:00:03.25 UTC, given last-first: two frames.
    req = JobRequest.model_validate(with_time({"instants": [
        "2012-06-23T15:00:03.250-05:00", "2012-06-23T20:00:00Z", "2012-06-23T15:00:00", "2012-06-23T14:00:00-06:00"]}))
    plan = plan_frames(req)
    assert [t.isoformat() for t in plan.times_utc] == ["2012-06-23T20:00:00+00:00", "2012-06-23T20:00:03.250000+00:00"]
    from shadowgt.timezones import request_warnings

    [w] = request_warnings(req)
    assert w["loc"] == ["time", "instants"]
    assert "sorted" in w["msg"] and "2 instants given more than once" in w["msg"], w
    assert request_warnings(JobRequest.model_validate(with_time({"instants": ["2012-06-23T15:00:00"]}))) == []


def test_instants_to_the_nanosecond_in_the_plan():
    req = JobRequest.model_validate(with_time({"instants": ["2012-06-23T20:00:00.123456789Z"]}))
    # pydantic keeps microseconds (datetime): the plan is exactly that, in nanoseconds.
    assert plan_frames(req).times_utc.asi8.tolist() == [pd.Timestamp("2012-06-23T20:00:00.123456Z").value]


def test_an_instants_jobs_masks_equal_a_range_jobs_at_the_same_times(tmp_path):
    ranged = with_time(RANGE)
    listed = with_time({"instants": ["2012-06-23T22:00:00Z", "2012-06-23T15:00:00", "2012-06-23T16:00:00-05:00"]})
    a = shadowgt.render(ranged, tmp_path / "range")
    b = shadowgt.render(listed, tmp_path / "instants")
    assert len(a.frames) == len(b.frames) == 3
    assert a.frames["time_utc"].tolist() == b.frames["time_utc"].tolist()
    for i in range(3):
        ma = read_mask_png(FrameStore(tmp_path / "range").frame_path(FileKind.mask, i))
        mb = read_mask_png(FrameStore(tmp_path / "instants").frame_path(FileKind.mask, i))
        assert ma.any() and np.array_equal(ma, mb), i
    # The sun moves between the frames: equal masks are not equal by accident.
    m0 = read_mask_png(FrameStore(tmp_path / "range").frame_path(FileKind.mask, 0))
    m2 = read_mask_png(FrameStore(tmp_path / "range").frame_path(FileKind.mask, 2))
    assert not np.array_equal(m0, m2)


# --- clock_offset_s ----------------------------------------------------------------------

@pytest.mark.parametrize("offset_s", [2.5, -3600.0, 86400.0 * 3 + 0.001])
def test_clock_offset_shifts_the_sun_by_exactly_that(offset_s):
    loc = JobRequest.model_validate(make_request()).location
    shifted = plan_sun(loc, TimeRange(**RANGE, clock_offset_s=offset_s))
    start = pd.Timestamp("2012-06-23T15:00:00", tz="America/Mexico_City") + pd.Timedelta(seconds=offset_s)
    moved = plan_sun(loc, TimeRange(start=start.to_pydatetime(), end=(start + pd.Timedelta(hours=2)).to_pydatetime(),
                                    step_s=3600))
    assert shifted.times_utc.equals(moved.times_utc)
    np.testing.assert_array_equal(shifted.sun_azimuth_deg, moved.sun_azimuth_deg)
    np.testing.assert_array_equal(shifted.sun_apparent_elevation_deg, moved.sun_apparent_elevation_deg)
    plain = plan_sun(loc, TimeRange(**RANGE))
    assert (shifted.times_utc - plain.times_utc == pd.Timedelta(seconds=offset_s)).all()
    # The same for a list of instants.
    listed = plan_sun(loc, TimeInstants(instants=[t.to_pydatetime() for t in plain.times_utc], clock_offset_s=offset_s))
    assert listed.times_utc.equals(moved.times_utc)
    np.testing.assert_array_equal(listed.sun_azimuth_deg, moved.sun_azimuth_deg)


def test_clock_offset_moves_the_daily_window_with_the_true_time():
    loc = JobRequest.model_validate(make_request()).location
    # Clock reads 16:59 and 17:01 local; 2 minutes late → true times 17:01 and 17:03: both outside [10, 17).
    t = TimeInstants(instants=["2012-06-23T16:59:00", "2012-06-23T17:01:00"], daily_window=["10:00", "17:00"])
    assert len(plan_sun(loc, t)) == 1
    assert len(plan_sun(loc, t.model_copy(update={"clock_offset_s": 120.0}))) == 0


def test_start_utc_includes_the_offset():
    req = JobRequest.model_validate(with_time({**RANGE, "clock_offset_s": -1.5}))
    assert req.start_utc.isoformat() == "2012-06-23T19:59:58.500000+00:00"
    assert req.end_utc.isoformat() == "2012-06-23T21:59:58.500000+00:00"


# --- footage sampling --------------------------------------------------------------------

def frames_of(ns, **kw):
    loc = JobRequest.model_validate(make_request()).location
    return footage_frames(TimeFootage(footage="f.mp4", **kw), np.asarray(ns, dtype=np.int64), loc).tolist()


def test_footage_sampling_every_frame_every_n_and_every_s():
    s = 10**9
    # 10 frames a second for 4 s, a gap of 10 s, then 5 more.
    ns = [k * s // 10 for k in range(40)] + [14 * s + k * s // 10 for k in range(5)]
    ns = [pd.Timestamp("2012-06-23T20:00:00Z").value + t for t in ns]
    assert frames_of(ns) == list(range(45))
    assert frames_of(ns, every_frames=20) == [0, 20, 40]
    # Every 1 s: frames 0, 10, 20, 30, then the first after the gap (40), nothing else within 14.4 s.
    assert frames_of(ns, every_s=1.0) == [0, 10, 20, 30, 40]
    # Every 0.25 s: the first frame in each quarter second (0.0, 0.3, 0.5, 0.8, 1.0 ...), then 14.0 and 14.3.
    assert frames_of(ns, every_s=0.25) == [k for k in range(40) if k % 5 in (0, 3)] + [40, 43]
    t0 = pd.Timestamp("2012-06-23T20:00:00Z")
    part = frames_of(ns, start=(t0 + pd.Timedelta(seconds=1.05)).isoformat(), end=(t0 + pd.Timedelta(seconds=2)).isoformat())
    assert part == list(range(11, 21))
    # A naive start is local in location.timezone (UTC-5 in June).
    assert frames_of(ns, start="2012-06-23T15:00:14", every_s=1.0) == [40]


def test_footage_every_s_does_not_drift_with_a_ntsc_rate():
    # 29.97 frames/s: frame k at k × 1001/30000 s. Every 60 s takes frame ceil(60 j × 30000/1001).
    ns = (np.arange(20000, dtype=np.int64) * 1001 * 10**9) // 30000
    got = frames_of(ns, every_s=60)
    want = [int(np.ceil(60 * j * 30000 / 1001 - 1e-9)) for j in range(12)]
    assert got == want


# --- errors ------------------------------------------------------------------------------

@pytest.mark.parametrize("time, loc, words", [
    ({"start": "2012-06-23T15:00:00", "end": "2012-06-23T16:00:00"}, "time.step_s", "field required"),
    ({"instants": ["2012-06-23T15:00:00"], "step_s": 60}, "time.step_s", "belongs to a time given as a range"),
    ({"instants": ["2012-06-23T15:00:00"], "footage": "a" * 32}, "time.footage", "not both"),
    ({"footage": "a" * 32, "instants": []}, "time.footage", "not both"),
    ({"footage": "a" * 32, "step_s": 60}, "time.step_s", "belongs to a time given as a range"),
    ({"instants": []}, "time.instants", "at least 1"),
    ({"instants": ["2012-06-23T15:00:00", 1340481600]}, "time.instants.1", "not a number"),
    ({"instants": ["2011-10-30T06:00:00", "2011-10-30T01:30:00"]}, "time.instants.1", "happens twice"),
    ({"instants": ["2011-04-03T02:30:00"]}, "time.instants.0", "does not exist"),
    ({"footage": "a" * 32, "every_s": 60, "every_frames": 3}, "time.every_frames", "not both"),
    ({"footage": "a" * 32, "every_frames": 0}, "time.every_frames", "greater than or equal to 1"),
    ({"footage": "a" * 32, "start": "2012-06-23T16:00:00", "end": "2012-06-23T15:00:00"}, "time.end", "before"),
    ({**RANGE, "clock_offset_s": "2"}, "time.clock_offset_s", "valid number"),
    ({**RANGE, "clock_offset_s": 4e9}, "time.clock_offset_s", "less than or equal"),
    ({"start": "2261-12-31T00:00:00Z", "end": "2261-12-31T00:00:00Z", "step_s": 1, "clock_offset_s": 86400 * 2},
     "time.clock_offset_s", "2262"),
    ({"instants": ["1678-01-01T00:00:00Z"], "clock_offset_s": -86400}, "time.clock_offset_s", "1677"),
    ("2012-06-23T15:00:00", "time", "object"),
])
def test_errors_name_the_field_under_time(time, loc, words):
    lines = lines_of(with_time(time))
    assert len(lines) == 1, lines
    where, msg = lines[0].split(": ", 1)
    assert where == loc and words.lower() in msg.lower(), lines
    assert not any(m in lines[0] for m in ("TimeRange", "TimeInstants", "TimeFootage", "function-wrap", "Value error"))


def test_the_schema_shows_three_forms():
    schema = JobRequest.model_json_schema()
    refs = [o["$ref"].rsplit("/", 1)[-1] for o in schema["properties"]["time"]["anyOf"]]
    assert refs == ["TimeRange", "TimeInstants", "TimeFootage"]
    defs = schema["$defs"]
    assert defs["TimeRange"]["required"] == ["start", "end", "step_s"]
    assert defs["TimeInstants"]["required"] == ["instants"]
    assert defs["TimeFootage"]["required"] == ["footage"]
    for name in refs:
        assert "clock_offset_s" in defs[name]["properties"], name
        # The form's own fields first, the shared ones after.
        assert list(defs[name]["properties"])[-3:] == ["clock_offset_s", "daily_window", "skip_night"]


# --- over HTTP ---------------------------------------------------------------------------

@pytest.fixture()
def client(redis_server, tmp_path):
    from fastapi.testclient import TestClient

    from service.app import create_app
    from shadowgt.settings import Settings

    redis_server.client().flushall()
    return TestClient(create_app(Settings(REDIS_URL=redis_server.url, SHADOWGT_DATA_DIR=tmp_path / "data")))


@pytest.mark.parametrize("path", ["/v1/jobs", "/v1/sun"])
def test_api_errors_name_the_field(client, path):
    def body(time):
        return with_time(time) if path == "/v1/jobs" else {"location": make_request()["location"], "time": time}

    r = client.post(path, json=body({"start": "2012-06-23T15:00:00", "end": "2012-06-23T16:00:00"}))
    assert r.status_code == 422 and [e["loc"] for e in r.json()["detail"]] == [["body", "time", "step_s"]], r.text
    r = client.post(path, json=body({"instants": ["2012-06-23T15:00:00"], "step_s": 3}))
    assert r.status_code == 422 and [e["loc"] for e in r.json()["detail"]] == [["body", "time", "step_s"]], r.text
    r = client.post(path, json=body({"instants": ["2012-06-23T15:00:00", "2011-10-30T01:30:00"]}))
    assert r.status_code == 422 and [e["loc"] for e in r.json()["detail"]] == [["body", "time", "instants", 1]], r.text


def test_post_sun_takes_instants_and_the_offset(client):
    loc = make_request()["location"]
    r = client.post("/v1/sun", json={"location": loc, "time": {
        "instants": ["2012-06-23T17:00:00", "2012-06-23T15:00:03.250-05:00"], "clock_offset_s": 2}})
    assert r.status_code == 200, r.text
    rows = r.json()
    assert [row["time_utc"] for row in rows] == ["2012-06-23T20:00:05.250000Z", "2012-06-23T22:00:02Z"]
    assert "sorted" in r.headers["X-Shadowgt-Warnings"]
    plain = client.post("/v1/sun", json={"location": loc, "time": "2012-06-23T15:00:05.250"}).json()
    assert rows[0]["sun_azimuth_deg"] == plain[0]["sun_azimuth_deg"]


def test_post_jobs_warns_of_instants_sorted(client):
    r = client.post("/v1/jobs", json=with_time({"instants": ["2012-06-23T16:00:00", "2012-06-23T15:00:00"]}))
    assert r.status_code == 202, r.text
    assert [w["loc"] for w in r.json()["warnings"]] == [["time", "instants"]]
    job = client.get(f"/v1/jobs/{r.json()['id']}").json()
    assert job["frames_total"] == 2
