"""Issue 14, round 2: hostile JSON bodies get a 4xx naming the field, never a 500.

Non-finite numbers anywhere (NaN, Infinity, -Infinity, 1e309), times pandas cannot plan,
intrinsics POV-Ray cannot take, lax types (``"2_0"``, ``" 2 "``, ``true``, Unicode digits),
and 422 bodies that echo only a short excerpt of the input. Through the real app on a real
redis-server (TestClient), since the 500s came from the HTTP layer (the 422 handler's JSON).
"""

from __future__ import annotations

import io
import json
import zipfile

import pytest
from fastapi import HTTPException
from fastapi.testclient import TestClient

from shadowgt import settings as limits
from shadowgt.request import JobRequest
from shadowgt.settings import Settings
from tests.conftest import make_request


@pytest.fixture()
def client(redis_server, tmp_path):
    from service.app import create_app

    redis_server.client().flushall()
    app = create_app(Settings(REDIS_URL=redis_server.url, SHADOWGT_DATA_DIR=tmp_path / "data"))
    # raise_server_exceptions=False: a bug must show as the 500 a client gets, not as a test error.
    return TestClient(app, raise_server_exceptions=False)


def _reject_constants(name):
    raise AssertionError(f"the response carries {name}, which is not JSON")


def post_raw(client, path: str, text: str):
    r = client.post(path, content=text.encode(), headers={"content-type": "application/json"})
    if r.headers.get("content-type", "").startswith("application/json"):
        r.parsed = json.loads(r.text, parse_constant=_reject_constants)  # strict JSON back
    return r


def locs(r) -> list[list]:
    return [e["loc"] for e in r.parsed["detail"]]


def job_text(**overrides) -> str:
    return json.dumps(make_request(**overrides))


def preview_text(req: dict | None = None, **extra) -> str:
    return json.dumps({"request": req or make_request(), **extra})


SUN = {"location": make_request()["location"], "time": "2012-06-23T15:00:00"}

# (endpoint, body with a slot X, the loc that must be named)
NONFINITE_CASES = [
    ("/v1/jobs", job_text().replace('"hfov_deg": 50', '"hfov_deg": X'), ["body", "camera", "hfov_deg"]),
    ("/v1/jobs", job_text().replace('"position_m": [2.0', '"position_m": [X'), ["body", "camera", "position_m", 0]),
    ("/v1/jobs", '{"location": X}', ["body", "location"]),
    ("/v1/jobs", job_text().replace('"timezone": "America/Mexico_City"', '"timezone": X'), ["body", "location", "timezone"]),
    ("/v1/jobs", job_text().replace('"width_px": 128', '"width_px": X'), ["body", "camera", "width_px"]),
    ("/v1/jobs", job_text().replace('"step_s": 60', '"step_s": X'), ["body", "time", "step_s"]),
    ("/v1/previews", preview_text().replace('"hfov_deg": 50', '"hfov_deg": X'), ["body", "request", "camera", "hfov_deg"]),
    ("/v1/previews", preview_text(frame_index=0).replace('"frame_index": 0', '"frame_index": X'), ["body", "frame_index"]),
    ("/v1/sun", json.dumps(SUN).replace('"latitude_deg": 20.57', '"latitude_deg": X'), ["body", "location", "latitude_deg"]),
    ("/v1/sun", '{"location": X, "time": "2012-06-23T15:00:00"}', ["body", "location"]),
]


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity", "1e309", "-1e309"])
@pytest.mark.parametrize("path, template, loc", NONFINITE_CASES, ids=[".".join(map(str, c[2][1:])) + "@" + c[0] for c in NONFINITE_CASES])
def test_non_finite_numbers_are_422_naming_the_field(client, path, template, loc, token):
    r = post_raw(client, path, template.replace("X", token, 1))
    assert r.status_code == 422, (r.status_code, r.text[:300])
    assert loc in locs(r), locs(r)


def test_422_echoes_only_a_short_excerpt_of_a_big_body(client):
    req = make_request()
    req["scene"]["objects"] = [dict(req["scene"]["objects"][0], base_m=[i * 0.001, 0, 0]) for i in range(4000)]
    req["location"]["latitude_deg"] = float("nan")  # Python's json writes NaN
    text = json.dumps(req)
    del req["time"]  # a body-level error ("time" missing) echoes the whole body as its input
    text_missing = json.dumps(req)
    assert len(text) > 300_000
    long_zone = text.replace('"timezone": "America/Mexico_City"', '"timezone": "' + "A" * 500_000 + '"')
    for body in (text, text_missing, text.replace('"type": "cylinder"', '"type": 7'), long_zone):
        r = post_raw(client, "/v1/jobs", body)
        assert r.status_code == 422
        assert len(r.content) < 16 * 1024, len(r.content)
        for e in r.parsed["detail"]:
            if isinstance(e.get("input"), str):
                assert len(e["input"]) <= limits.MAX_ERROR_INPUT_CHARS


@pytest.mark.parametrize("body, why", ids=lambda v: v if len(v) < 40 else "long", argvalues=[
    ("[" * 100_000 + "]" * 100_000, "nested past Python's recursion limit"),
    ('{"location": ' + "9" * 5000 + "}", "an integer over int's 4300 digits"),
    ('{"location": {"latitude_deg": 1e999999}}', "an overflowing exponent"),
    ("{not json", "not JSON"),
    ("", "empty"),
])
def test_unparseable_bodies_are_4xx(client, body, why):
    r = post_raw(client, "/v1/jobs", body)
    assert r.status_code == 422, (why, r.status_code, r.text[:200])
    assert len(r.content) < 4096


def test_a_body_that_is_not_utf8_is_400(client):
    r = client.post("/v1/jobs", content=b'{"location": "\xff\xfe"}', headers={"content-type": "application/json"})
    assert r.status_code == 400


# --- times that cannot be planned ------------------------------------------------


@pytest.mark.parametrize("time_changes, loc", [
    ({"step_s": 5e-324}, ["body", "time", "step_s"]),  # was OverflowError in math.floor(inf)
    ({"step_s": 1e-12, "end": "2012-06-23T15:00:00.000001"}, ["body", "time", "step_s"]),  # 0 ns: ZeroDivisionError
    ({"start": "3000-06-23T15:00:00", "end": "3000-06-23T15:10:00"}, ["body", "time", "start"]),
    ({"start": "1600-06-23T15:00:00", "end": "1600-06-23T15:10:00"}, ["body", "time", "start"]),
    ({"start": "0001-01-01T00:00:00", "end": "0001-01-01T00:10:00"}, ["body", "time", "start"]),
    ({"start": "0001-01-01T00:00:00+05:00", "end": "0001-01-01T00:10:00+05:00"}, ["body", "time", "start"]),
    ({"start": "9999-12-31T23:00:00", "end": "9999-12-31T23:50:00"}, ["body", "time", "start"]),
    ({"start": "9999-12-31T23:00:00-05:00", "end": "9999-12-31T23:50:00-05:00"}, ["body", "time", "start"]),
    ({"end": "2262-06-23T15:00:00"}, ["body", "time", "end"]),
])
def test_times_that_cannot_be_planned_are_422(client, time_changes, loc):
    req = make_request()
    req["time"].update(time_changes)
    for path, body, prefix in (("/v1/jobs", req, []), ("/v1/previews", {"request": req}, ["request"])):
        r = post_raw(client, path, json.dumps(body))
        assert r.status_code == 422, (path, r.status_code, r.text[:300])
        want = [loc[0], *prefix, *loc[1:]]
        assert want in locs(r), (want, locs(r))


def test_a_step_of_5e_324_s_cannot_overflow_the_step_count():
    """check_time_range is public (SunRequest uses it): it must refuse, not overflow, whatever step it gets."""
    from shadowgt.request import Location, RequestFieldError, TimeRange, check_time_range

    req = make_request()
    loc = Location.model_validate(req["location"])
    time = TimeRange.model_construct(**{**TimeRange.model_validate(req["time"]).__dict__, "step_s": 5e-324})
    with pytest.raises(RequestFieldError) as e:
        check_time_range(loc, time)
    assert e.value.loc == ("time", "step_s")


@pytest.mark.parametrize("instant", ["9999-12-31T23:59:59-05:00", "0001-01-01T00:00:00+14:00", "3000-01-01T00:00:00"])
def test_sun_for_an_instant_outside_the_plannable_years_is_422(client, instant):
    r = post_raw(client, "/v1/sun", json.dumps({"location": SUN["location"], "time": instant}))
    assert r.status_code == 422, r.text[:300]
    assert any(loc[:2] == ["body", "time"] for loc in locs(r))


def test_the_plannable_years_plan():
    """The bounds are not arbitrary: the first and last plannable years do plan."""
    from shadowgt.plan import plan_frames

    for year in (limits.MIN_TIME_YEAR, limits.MAX_TIME_YEAR):
        req = make_request()
        req["time"].update(start=f"{year}-06-23T15:00:00", end=f"{year}-06-23T15:02:00")
        assert len(plan_frames(JobRequest.model_validate(req))) == 3


# --- intrinsics POV-Ray cannot take ----------------------------------------------


def calibrated(fx: float, width: int = 128, height: int = 96) -> dict:
    req = make_request()
    cam = req["camera"]
    cam.pop("hfov_deg")
    cam.update(width_px=width, height_px=height,
               intrinsics={"fx_px": fx, "fy_px": fx, "cx_px": width / 2, "cy_px": height / 2})
    return req


def test_a_focal_length_of_5e_324_px_is_422_for_jobs_and_previews(client):
    r = post_raw(client, "/v1/jobs", json.dumps(calibrated(5e-324)))
    assert r.status_code == 422 and ["body", "camera", "intrinsics", "fx_px"] in locs(r), r.text[:300]
    r = post_raw(client, "/v1/previews", json.dumps({"request": calibrated(5e-324, 4096, 3072)}))
    assert r.status_code == 422 and ["body", "request", "camera", "intrinsics", "fx_px"] in locs(r), r.text[:300]


def test_the_smallest_focal_length_allowed_renders_and_previews(client, tmp_path):
    """Bounded to what renders: at the bound a frame renders; a big camera's preview (scaled
    to 512 px, its fx shrunk with it) is accepted, not a 500."""
    from shadowgt.pipeline import FrameRenderer, FrameStatus
    from shadowgt.plan import plan_frames
    from shadowgt.store import FrameStore

    w, h = 32, 24
    fx = (w / 2) / limits.MAX_PINHOLE_SLOPE
    req = calibrated(fx, w, h)
    req["time"]["end"] = req["time"]["start"]
    job = JobRequest.model_validate(req)
    results = FrameRenderer(job, plan_frames(job), FrameStore(tmp_path / "out")).render([0])
    assert results[0].status is FrameStatus.done, results[0].error
    with pytest.raises(ValueError, match="optical axis"):
        JobRequest.model_validate(calibrated(fx * 0.999, w, h))
    big = calibrated((4096 / 2) / limits.MAX_PINHOLE_SLOPE, 4096, 3072)
    r = post_raw(client, "/v1/previews", json.dumps({"request": big}))
    assert r.status_code == 202, r.text[:300]
    # At the bound, the preview's scaled copy (2542 → 512 px) rounds a few ulps over it: still a preview.
    odd = calibrated(1833.4714614566997 / limits.MAX_PINHOLE_SLOPE, 2542, 1842)
    odd["camera"]["intrinsics"]["cx_px"] = 1833.4714614566997
    r = post_raw(client, "/v1/previews", json.dumps({"request": odd}))
    assert r.status_code == 202, r.text[:300]


@pytest.mark.parametrize("camera, loc", [({"hfov_deg": 5e-324}, ["hfov_deg"]), ({"hfov_deg": 1e-9}, ["hfov_deg"]),
                                         ({"sensor_width_mm": 1e-300, "focal_length_mm": 1e4}, ["focal_length_mm"])])
def test_a_view_too_narrow_to_render_is_422_not_500(client, camera, loc):
    """An hfov of 5e-324° made tan() 0 and the camera check divide by it (a 500)."""
    req = make_request()
    req["camera"].pop("hfov_deg")
    req["camera"].update(camera)
    r = post_raw(client, "/v1/jobs", json.dumps(req))
    assert r.status_code == 422 and ["body", "camera", *loc] in locs(r), r.text[:300]
    assert "too narrow" in r.text


def test_the_narrowest_view_allowed_renders(tmp_path):
    import math

    from shadowgt.pipeline import FrameRenderer, FrameStatus
    from shadowgt.plan import plan_frames
    from shadowgt.store import FrameStore

    # The rows' slope is the tighter one: 24/32 of the columns'.
    hfov = 2 * math.degrees(math.atan(limits.MIN_PINHOLE_SLOPE * 32 / 24))
    req = make_request()
    req["camera"].update(hfov_deg=hfov * 1.000001, width_px=32, height_px=24)
    req["time"]["end"] = req["time"]["start"]
    job = JobRequest.model_validate(req)
    results = FrameRenderer(job, plan_frames(job), FrameStore(tmp_path / "out")).render([0])
    assert results[0].status is FrameStatus.done, results[0].error
    req["camera"]["hfov_deg"] = hfov * 0.999
    with pytest.raises(ValueError, match="too narrow"):
        JobRequest.model_validate(req)


# --- strict types, ASCII digits --------------------------------------------------


@pytest.mark.parametrize("value", ["2_0", " 20 ", "20", True, 20.0, "٢٠"])
def test_integers_are_json_integers(client, value):
    req = make_request()
    req["camera"]["width_px"] = value
    r = post_raw(client, "/v1/jobs", json.dumps(req))
    assert r.status_code == 422 and ["body", "camera", "width_px"] in locs(r), r.text[:300]


@pytest.mark.parametrize("field, value", [("hfov_deg", "50"), ("hfov_deg", " 50 "), ("hfov_deg", "5_0"),
                                          ("hfov_deg", True), ("position_m", ["2", -3, 1.6])])
def test_numbers_are_json_numbers(client, field, value):
    req = make_request()
    req["camera"][field] = value
    r = post_raw(client, "/v1/jobs", json.dumps(req))
    assert r.status_code == 422 and any(loc[:3] == ["body", "camera", field] for loc in locs(r)), r.text[:300]


@pytest.mark.parametrize("field, value", [("images", 1), ("images", 0), ("images", "true"), ("antialias", "yes")])
def test_booleans_are_json_booleans(client, field, value):
    req = make_request()
    req["output"][field] = value
    r = post_raw(client, "/v1/jobs", json.dumps(req))
    assert r.status_code == 422 and ["body", "output", field] in locs(r), r.text[:300]


@pytest.mark.parametrize("value", [True, "1", 1.0, " 1"])
def test_a_frame_index_is_a_json_integer(client, value):
    r = post_raw(client, "/v1/previews", preview_text(frame_index=value))
    assert r.status_code == 422 and ["body", "frame_index"] in locs(r), r.text[:300]


@pytest.mark.parametrize("window", [["1٠:00", "17:00"], ["10:00", "1٧:00"], ["١٠:٠٠", "17:00"], ["10:0٠", "17:00"],
                                    ["１０:00", "17:00"]])
def test_daily_windows_take_ascii_digits_only(client, window):
    req = make_request()
    req["time"]["daily_window"] = window
    r = post_raw(client, "/v1/jobs", json.dumps(req))
    assert r.status_code == 422 and ["body", "time", "daily_window"] in locs(r), r.text[:300]


@pytest.mark.parametrize("name", ["masks/٠٠٠٠٠٠.png", "٠٠٠٠٠١.png", "masks/00000٣.png", "masks/００００００.png"])
def test_mask_names_take_ascii_digits_only(name):
    from shadowgt.evaluation import EvaluationError, prediction_members

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr(name, b"png")
    with zipfile.ZipFile(buf) as zf, pytest.raises(EvaluationError, match="not a mask name"):
        prediction_members(zf, [0])


@pytest.mark.parametrize("path, query, name", [
    ("/v1/jobs", "limit=1&limit=2", "limit"),
    ("/v1/timezone", "longitude_deg=2&latitude_deg=1&latitude_deg=3", "latitude_deg"),
])
def test_a_query_parameter_given_twice_is_422_naming_it(client, path, query, name):
    """FastAPI keeps the last of repeated values: the caller would not learn the first was dropped."""
    r = client.get(f"{path}?{query}")
    assert r.status_code == 422, r.text
    assert [e["loc"] for e in r.json()["detail"]] == [["query", name]] and "more than once" in r.text
    # Each once, and a parameter the route does not take repeated, is as before.
    once = query.rsplit("&", 1)[0]
    assert client.get(f"{path}?{once}&x=1&x=2").status_code == 200
