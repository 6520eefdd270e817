"""422s in the contract's terms: no pydantic internals in any loc or msg, over a sweep of bad inputs
to every endpoint that validates a body (/v1/jobs, /v1/sun, /v1/previews, /v1/camera-poses), and in
the CLI's error lines (the same formatter)."""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path

import pytest
from pydantic import ValidationError

from shadowgt.request import JobRequest, format_validation_errors


EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
REQ = json.loads((EXAMPLES / "paper_cylinder.json").read_text())

# What pydantic says and a person should never read.
INTERNALS = re.compile(r"function-|after validation|\w+\[[^\]]*\]|model_type|Value error,|TimeRange|json-or-python|"
                       r"dictionary or instance|object to extract fields|lax-or-strict|tagged-union|discriminator|"
                       r"Input tag|Assertion failed|cv2|OpenCV|\(-215")


def edited(edit) -> dict:
    d = copy.deepcopy(REQ)
    edit(d)
    return d


def _set(path: str, value):
    def edit(d):
        *head, last = path.split(".")
        o = d
        for k in head:
            o = o[int(k)] if isinstance(o, list) else o.setdefault(k, {})
        if value is ...:
            del o[last]
        elif isinstance(o, list):
            o[int(last)] = value
        else:
            o[last] = value
    return edit


HEIGHTFIELD = {"origin_m": [-1, -1], "cell_m": 1.0, "elevations_m": [[0, 0], [1]]}
BAD_REQUESTS = {  # name -> (edit, the loc it must name, less "body")
    "step blank": (_set("time.step_s", ...), ["time", "step_s"]),
    "step text": (_set("time.step_s", "sixty"), ["time", "step_s"]),
    "start garbage": (_set("time.start", "yesterday"), ["time", "start"]),
    "time a string": (_set("time", "2012-06-23T15:00:00"), ["time"]),
    "zone blank": (_set("location.timezone", ""), ["location", "timezone"]),
    "latitude text": (_set("location.latitude_deg", "north"), ["location", "latitude_deg"]),
    "terrain row short": (_set("scene.ground.heightfield", HEIGHTFIELD), ["scene", "ground", "heightfield", "elevations_m", 1]),
    "object unknown type": (_set("scene.objects", [{"type": "pyramid"}]), ["scene", "objects", 0]),
    "object not an object": (_set("scene.objects", [5]), ["scene", "objects", 0]),
    "object without type": (_set("scene.objects", [{"radius_m": 1}]), ["scene", "objects", 0]),
    "base too short": (_set("scene.objects", [{"type": "cylinder", "base_m": [0, 0], "radius_m": 1, "height_m": 1}]),
                       ["scene", "objects", 0, "cylinder", "base_m"]),
    "mesh by file name": (_set("scene.objects", [{"type": "mesh", "asset": "pavilion.obj"}]), ["scene", "objects", 0, "mesh", "asset"]),
    "window garbage": (_set("time.daily_window", ["25:00", "x"]), ["time", "daily_window"]),
    "rotation half": (_set("camera.rotation_deg", {"yaw": 3}), ["camera", "rotation_deg"]),
    "intrinsics half": (_set("camera.intrinsics", {"fx_px": 3}), ["camera", "intrinsics"]),
    "camera a list": (_set("camera", [1, 2]), ["camera"]),
    "lighting bad": (_set("scene.lighting", {"model": "overcast"}), ["scene", "lighting"]),
}


def assert_plain(detail: list[dict], where: str) -> None:
    assert isinstance(detail, list) and detail, (where, detail)
    for e in detail:
        for part in e["loc"]:
            assert isinstance(part, int) or not INTERNALS.search(str(part)), (where, e)
            assert isinstance(part, int) or part[:1].islower() or part.startswith("_"), (where, e)  # field names only
        assert not INTERNALS.search(e["msg"]), (where, e)


def names(detail: list[dict], loc: list) -> bool:
    return any(e["loc"][: len(loc)] == loc for e in detail)


def test_every_endpoint_answers_bad_input_in_the_contracts_terms(stack):
    client, *_ = stack
    for name, (edit, loc) in BAD_REQUESTS.items():
        bad = edited(edit)
        r = client.post("/v1/jobs", json=bad)
        assert r.status_code == 422, (name, r.text)
        assert_plain(r.json()["detail"], f"jobs {name}")
        assert names(r.json()["detail"], ["body", *loc]), (name, r.json()["detail"])
        r = client.post("/v1/previews", json={"request": bad, "frame_index": 0})
        assert r.status_code == 422, (name, r.text)
        assert_plain(r.json()["detail"], f"previews {name}")
        assert names(r.json()["detail"], ["body", "request", *loc]), (name, r.json()["detail"])
        if loc[0] in ("location", "time") and name != "time a string":  # /v1/sun takes an instant
            r = client.post("/v1/sun", json={"location": bad["location"], "time": bad["time"]})
            assert r.status_code == 422, (name, r.text)
            assert_plain(r.json()["detail"], f"sun {name}")
            assert names(r.json()["detail"], ["body", *loc]), (name, r.json()["detail"])


def test_sun_names_the_field_of_the_range_it_was_given(stack):
    """/v1/sun's time is an instant or a range: a range's error is the range's field, with no word of the instant."""
    client, *_ = stack
    no_step = {k: v for k, v in REQ["time"].items() if k != "step_s"}
    r = client.post("/v1/sun", json={"location": REQ["location"], "time": no_step})
    assert r.status_code == 422
    assert r.json()["detail"] == [{"type": "missing", "loc": ["body", "time", "step_s"], "msg": "Field required", "input": no_step}] or \
        [(e["loc"], e["msg"]) for e in r.json()["detail"]] == [(["body", "time", "step_s"], "Field required")]
    # An instant that does not parse is the instant's error, not the range's.
    r = client.post("/v1/sun", json={"location": REQ["location"], "time": "noon"})
    assert r.status_code == 422
    [e] = r.json()["detail"]
    assert e["loc"] == ["body", "time"] and "ISO 8601" in e["msg"], e
    # Neither an instant nor a range: one error saying what it may be.
    r = client.post("/v1/sun", json={"location": REQ["location"], "time": [1, 2]})
    [e] = r.json()["detail"]
    assert e["loc"] == ["body", "time"] and e["msg"] == "must be an ISO 8601 date and time or a JSON object", e
    r = client.post("/v1/sun", json={"location": REQ["location"], "time": 5})
    [e] = r.json()["detail"]
    assert e["loc"] == ["body", "time"] and "date and time" in e["msg"], e


def test_terrain_rows_are_named_by_index(stack):
    client, *_ = stack
    r = client.post("/v1/jobs", json=edited(_set("scene.ground.heightfield", HEIGHTFIELD)))
    [e] = [e for e in r.json()["detail"] if e["loc"][:5] == ["body", "scene", "ground", "heightfield", "elevations_m"]]
    assert e["loc"] == ["body", "scene", "ground", "heightfield", "elevations_m", 1]
    assert e["msg"] == "should have at least 2 items, not 1"


POSE_OK = {"intrinsics": {"fx_px": 600.0, "fy_px": 600.0, "cx_px": 320.0, "cy_px": 240.0}, "width_px": 640, "height_px": 480,
           "points": [{"image_px": [102.5, 377.0], "world_m": [0, 0, 0]}, {"image_px": [530.0, 380.5], "world_m": [4, 0, 0]},
                      {"image_px": [500.5, 160.0], "world_m": [4, 6, 0]}, {"image_px": [140.0, 150.5], "world_m": [0, 6, 0]},
                      {"image_px": [318.0, 120.0], "world_m": [2, 3, 2.5]}]}


def test_camera_poses_bad_bodies(stack):
    client, *_ = stack
    bad_bodies = [
        {**POSE_OK, "intrinsics": {"fx_px": 600}},
        {**POSE_OK, "width_px": "wide"},
        {**POSE_OK, "points": [{"image_px": [1], "world_m": "x"}] * 4},
        {**POSE_OK, "points": "none"},
        {**POSE_OK, "extra": 1},
        [1, 2],
    ]
    for body in bad_bodies:
        r = client.post("/v1/camera-poses", json=body)
        assert r.status_code == 422, r.text
        assert_plain(r.json()["detail"], json.dumps(body)[:80])


@pytest.mark.parametrize("name", sorted(BAD_REQUESTS))
def test_the_cli_lines_are_plain_too(name):
    edit, loc = BAD_REQUESTS[name]
    with pytest.raises(ValidationError) as e:
        JobRequest.model_validate(edited(edit))
    lines = format_validation_errors(e.value)
    assert lines and not any(INTERNALS.search(line) for line in lines), lines
    assert any(line.startswith(".".join(map(str, loc))) for line in lines), lines
