"""Every validation rule of the job request (shadowgt/models.py), each naming its field.

Errors are checked through ``format_validation_errors`` lines, which look like
``camera.hfov_deg: Input should be less than 180``: the part before ``": "`` is
the field path, the rest the reason. Cases mutate a fresh copy of the
contract's example request (a 64 x 48 image, so nothing here is slow).
"""

from __future__ import annotations

import copy
import json
import math
from datetime import datetime, timedelta, timezone

import pytest
from pydantic import ValidationError

from shadowgt import settings as limits
from shadowgt.cli import EXIT_BAD_REQUEST, main
from shadowgt.request import JobRequest, Output, RequestFieldError, format_validation_errors
from shadowgt.plan import plan_frames


def valid_request() -> dict:
    """The contract's example job request, with a small image; a fresh dict on every call."""
    return {
        "location": {
            "latitude_deg": 20.57,
            "longitude_deg": -100.37,
            "elevation_m": 1857,
            "timezone": "America/Mexico_City",
            "north_reference": "true",
        },
        "time": {
            "start": "2012-06-23T15:00:00",
            "end": "2012-06-23T20:00:00",
            "step_s": 60,
            "daily_window": ["10:00", "17:00"],
            "skip_night": True,
        },
        "camera": {
            "position_m": [2.0, -3.0, 1.6],
            "look_at_m": [0.0, 0.0, 0.3],
            "hfov_deg": 50,
            "width_px": 64,
            "height_px": 48,
        },
        "scene": {
            "ground": {"color": [0.6, 0.6, 0.6]},
            "objects": [
                {
                    "type": "cylinder",
                    "base_m": [0, 0, 0],
                    "radius_m": 0.15,
                    "height_m": 1.0,
                    "color": [0.9, 0.8, 0.2],
                }
            ],
        },
        "output": {"mask_method": "exact", "images": True},
    }


# one valid object of each type, appended to the scene as objects.1
OBJECTS = {
    "box": {"type": "box", "center_m": [3, 3, 0.5], "size_m": [1, 2, 1], "yaw_deg": 30},
    "cylinder": {"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 0.15, "height_m": 1.0},
    "sphere": {"type": "sphere", "center_m": [1, 1, 1], "radius_m": 0.5},
    "cone": {"type": "cone", "base_m": [0, 2, 0], "radius_m": 0.5, "height_m": 1.0, "top_radius_m": 0.1},
    "prism": {"type": "prism", "footprint_m": [[5, 5], [8, 5], [8, 9], [5, 9]], "height_m": 6.0},
    "tree": {
        "type": "tree",
        "base_m": [-3, 2, 0],
        "trunk_radius_m": 0.1,
        "trunk_height_m": 1.5,
        "crown_radius_m": 1.0,
        "crown_height_m": 2.0,
        "crown_shape": "cone",
    },
}


def with_object(obj: dict) -> dict:
    """The valid request with ``obj`` added to the scene (it is ``scene.objects.1``)."""
    d = valid_request()
    d["scene"]["objects"].append(copy.deepcopy(obj))
    return d


def obj(kind: str, **changes) -> dict:
    o = copy.deepcopy(OBJECTS[kind])
    o.update(changes)
    return o


def errors(data: dict) -> list[str]:
    """The request's error lines; fails the test when the request is valid."""
    with pytest.raises(ValidationError) as info:
        JobRequest.model_validate(data)
    lines = format_validation_errors(info.value)
    assert lines, "a ValidationError without errors"
    return lines


def split(line: str) -> tuple[str, str]:
    loc, _, msg = line.partition(": ")
    return loc, msg


def assert_names(data: dict, loc: str, *words: str) -> list[str]:
    """Validation fails with a line for exactly ``loc`` whose reason holds every word."""
    lines = errors(data)
    hits = [line for line in lines if split(line)[0] == loc]
    assert hits, f"no error names {loc!r}; got {lines}"
    assert any(all(w.lower() in split(h)[1].lower() for w in words) for h in hits), (
        f"the error for {loc!r} does not mention {words}; got {hits}"
    )
    return lines


def accepted(data: dict) -> JobRequest:
    try:
        return JobRequest.model_validate(data)
    except ValidationError as e:  # pragma: no cover - the message is the point
        pytest.fail(f"a valid request was rejected: {format_validation_errors(e)}")


def test_the_example_request_is_valid():
    req = accepted(valid_request())
    assert req.camera.horizontal_fov_deg == 50
    # every object type's example is valid too
    d = valid_request()
    d["scene"]["objects"] = [copy.deepcopy(o) for o in OBJECTS.values()]
    assert [o.type for o in accepted(d).scene.objects] == list(OBJECTS)


def test_valid_request_is_a_fresh_dict():
    a = valid_request()
    a["camera"]["position_m"][0] = 99
    assert valid_request()["camera"]["position_m"][0] == 2.0


# ---------------------------------------------------------------------------
# unknown fields, at every level


def _put(path: tuple, key: str, value=1):
    def mutate(d: dict) -> dict:
        target = d
        for p in path:
            target = target[p]
        target[key] = value
        return d

    return mutate


@pytest.mark.parametrize(
    "path, key, loc",
    [
        ((), "extra_field", "extra_field"),
        (("location",), "latitude", "location.latitude"),
        (("time",), "stop", "time.stop"),
        (("camera",), "fov_deg", "camera.fov_deg"),
        (("scene",), "lights", "scene.lights"),
        (("scene", "ground"), "colour", "scene.ground.colour"),
        (("output",), "format", "output.format"),
    ],
)
def test_unknown_field_rejected(path, key, loc):
    d = _put(path, key)(valid_request())
    assert_names(d, loc, "extra inputs are not permitted")


def test_typo_in_cylinder_names_the_union_member_path():
    d = valid_request()
    d["scene"]["objects"][0]["heigth_m"] = 2.0
    lines = assert_names(d, "scene.objects.0.cylinder.heigth_m", "extra inputs are not permitted")
    assert lines == ["scene.objects.0.cylinder.heigth_m: Extra inputs are not permitted"]


@pytest.mark.parametrize("kind", sorted(OBJECTS))
def test_unknown_field_rejected_in_each_object_type(kind):
    d = with_object(obj(kind, colour=[1, 0, 0]))
    assert_names(d, f"scene.objects.1.{kind}.colour", "extra inputs are not permitted")


def test_tree_takes_trunk_and_crown_colours_not_color():
    assert_names(with_object(obj("tree", color=[1, 1, 1])), "scene.objects.1.tree.color", "extra")


# ---------------------------------------------------------------------------
# location


@pytest.mark.parametrize(
    "field, value, reason",
    [
        ("latitude_deg", 90.0001, "less than or equal to 90"),
        ("latitude_deg", -90.5, "greater than or equal to -90"),
        ("latitude_deg", 1000, "less than or equal to 90"),
        ("longitude_deg", 180.01, "less than or equal to 180"),
        ("longitude_deg", -181, "greater than or equal to -180"),
        ("elevation_m", -1000.1, "greater than or equal to -1000"),
        ("elevation_m", 10000.1, "less than or equal to 10000"),
        ("pressure_pa", 10000, "greater than 10000"),
        ("pressure_pa", 5000, "greater than 10000"),
        ("pressure_pa", 120000, "less than 120000"),
        ("temperature_c", -90.1, "greater than or equal to -90"),
        ("temperature_c", 60.1, "less than or equal to 60"),
        ("timezone", "Mars/Olympus_Mons", "unknown IANA time zone"),
        ("timezone", "../../etc/passwd", "unknown IANA time zone"),
        ("timezone", "/etc/localtime", "unknown IANA time zone"),
        ("timezone", "", "unknown IANA time zone"),
        ("timezone", "america/mexico_city", "unknown IANA time zone"),
        ("north_reference", "grid", "'true' or 'magnetic'"),
    ],
)
def test_location_bounds(field, value, reason):
    d = valid_request()
    d["location"][field] = value
    assert_names(d, f"location.{field}", reason)


@pytest.mark.parametrize(
    "field, value",
    [
        ("latitude_deg", 90),
        ("latitude_deg", -90),
        ("longitude_deg", 180),
        ("longitude_deg", -180),
        ("elevation_m", -1000),
        ("elevation_m", 10000),
        ("pressure_pa", 101325),
        ("temperature_c", -90),
        ("temperature_c", 60),
        ("timezone", "UTC"),
        ("timezone", "Europe/Berlin"),
    ],
)
def test_location_edges_accepted(field, value):
    d = valid_request()
    d["location"][field] = value
    accepted(d)


def test_timezone_error_does_not_echo_a_huge_value():
    d = valid_request()
    d["location"]["timezone"] = "x" * 10_000
    lines = assert_names(d, "location.timezone", "unknown IANA time zone")
    assert all(len(line) < 300 for line in lines)


# ---------------------------------------------------------------------------
# time


@pytest.mark.parametrize("step", [0, -1, -0.001])
def test_step_must_be_positive(step):
    d = valid_request()
    d["time"]["step_s"] = step
    assert_names(d, "time.step_s", "greater than or equal to", f"{limits.MIN_TIME_STEP_S:g}")


def test_step_at_most_a_leap_year():
    d = valid_request()
    d["time"]["step_s"] = 366 * 86400 + 1
    assert_names(d, "time.step_s", "less than or equal to")


def test_end_before_start_names_end():
    d = valid_request()
    d["time"]["end"] = "2012-06-23T14:59:59"
    assert_names(d, "time.end", "must not be before time.start")


def test_end_equal_to_start_is_one_frame():
    d = valid_request()
    d["time"]["end"] = d["time"]["start"]
    accepted(d)


def test_end_before_start_compared_in_utc():
    # 15:00 local (UTC-5 in June) is 20:00 UTC; 19:00Z is before it
    d = valid_request()
    d["time"]["end"] = "2012-06-23T19:00:00Z"
    assert_names(d, "time.end", "before time.start")
    d["time"]["end"] = "2012-06-23T21:00:00Z"
    accepted(d)


@pytest.mark.parametrize("field", ["start", "end"])
@pytest.mark.parametrize("value", ["2012-02-30T12:00:00", "2011-02-29T12:00:00", "2012-13-01T00:00:00", "not a time"])
def test_impossible_calendar_dates(field, value):
    d = valid_request()
    d["time"]["start"] = "2012-02-01T12:00:00"
    d["time"]["end"] = "2012-03-31T12:00:00"
    d["time"]["step_s"] = 3600
    d["time"][field] = value
    assert_names(d, f"time.{field}")


def _mexico(start: str, end: str) -> dict:
    d = valid_request()
    d["time"].update(start=start, end=end, daily_window=None, skip_night=False)
    return d


# America/Mexico_City 2011: DST began Sun 3 April at 02:00 (to 03:00), ended Sun 30 October at 02:00 (to 01:00)
SKIPPED = "2011-04-03T02:30:00"
REPEATED = "2011-10-30T01:30:00"


@pytest.mark.parametrize(
    "start, end, loc, reason",
    [
        (SKIPPED, "2011-04-03T06:00:00", "time.start", "does not exist"),
        ("2011-04-03T00:00:00", SKIPPED, "time.end", "does not exist"),
        (REPEATED, "2011-10-30T06:00:00", "time.start", "happens twice"),
        ("2011-10-30T00:00:00", REPEATED, "time.end", "happens twice"),
    ],
)
def test_dst_skipped_and_repeated_local_times_rejected(start, end, loc, reason):
    lines = assert_names(_mexico(start, end), loc, reason, "America/Mexico_City", "UTC offset")
    assert len(lines) == 1


@pytest.mark.parametrize(
    "start, end, start_utc, end_utc",
    [
        # 02:30-06:00 is before the change, so it is 08:30Z
        (SKIPPED + "-06:00", "2011-04-03T06:00:00", "2011-04-03T08:30:00+00:00", "2011-04-03T11:00:00+00:00"),
        (SKIPPED + "Z", "2011-04-03T06:00:00", "2011-04-03T02:30:00+00:00", "2011-04-03T11:00:00+00:00"),
        # the first 01:30 (CDT, -05:00) and the second (CST, -06:00)
        (REPEATED + "-05:00", REPEATED + "-06:00", "2011-10-30T06:30:00+00:00", "2011-10-30T07:30:00+00:00"),
    ],
)
def test_dst_times_with_an_offset_accepted(start, end, start_utc, end_utc):
    req = accepted(_mexico(start, end))
    assert req.start_utc.isoformat() == start_utc
    assert req.end_utc.isoformat() == end_utc


def test_times_next_to_dst_changes_accepted():
    req = accepted(_mexico("2011-04-03T01:59:00", "2011-04-03T03:00:00"))
    assert (req.end_utc - req.start_utc).total_seconds() == 60  # 01:59 CST -> 03:00 CDT
    accepted(_mexico("2011-10-30T00:59:00", "2011-10-30T02:00:00"))


@pytest.mark.parametrize(
    "window, reason",
    [
        (["10h00", "17:00"], "HH:MM"),
        (["10:00", "5pm"], "HH:MM"),
        (["25:00", "17:00"], "HH:MM"),
        (["10:60", "17:00"], "HH:MM"),
        (["", "17:00"], "HH:MM"),
        (["10:00+01:00", "17:00"], "take no offset"),
        (["10:00", "10:00"], "must differ"),
        (["10:00", "10:00:00"], "must differ"),
        (["10:00"], "at least 2 items"),
        ([], "at least 2 items"),
        (["10:00", "12:00", "17:00"], "at most 2 items"),
        ([10, 17], "valid string"),
        ("10:00-17:00", "valid list"),
    ],
)
def test_daily_window_rules(window, reason):
    d = valid_request()
    d["time"]["daily_window"] = window
    lines = errors(d)
    assert any(split(line)[0].startswith("time.daily_window") and reason.lower() in line.lower() for line in lines), lines


@pytest.mark.parametrize("window", [["10:00", "17:00"], ["22:00", "04:00"], ["10:00:30", "17:15:00"]])
def test_daily_window_accepted(window):
    d = valid_request()
    d["time"]["daily_window"] = window
    accepted(d)


def test_too_many_time_steps_names_step_s():
    d = valid_request()
    d["time"].update(start="2012-06-01T00:00:00", end="2012-06-30T00:00:00", step_s=1)
    assert_names(d, "time.step_s", "steps", str(limits.MAX_TIME_STEPS))


def test_time_steps_at_the_limit_accepted():
    # MAX_TIME_STEPS steps exactly: end = start + (MAX - 1) s; one second more is too many
    d = valid_request()
    d["time"].update(start="2012-06-01T00:00:00Z", step_s=1, daily_window=None, skip_night=False)
    start = datetime(2012, 6, 1, tzinfo=timezone.utc)
    d["time"]["end"] = (start + timedelta(seconds=limits.MAX_TIME_STEPS - 1)).isoformat()
    accepted(d)
    d["time"]["end"] = (start + timedelta(seconds=limits.MAX_TIME_STEPS)).isoformat()
    assert_names(d, "time.step_s", "steps")


def test_too_many_frames_after_planning_names_time():
    req = accepted(valid_request())  # 15:00-17:00 local at 60 s: 120 frames
    with pytest.raises(RequestFieldError) as info:
        plan_frames(req, max_frames=10)
    assert info.value.loc == ("time",)
    assert "at most 10" in info.value.msg
    assert str(info.value).startswith("time: ")


def test_frames_within_the_planning_limit():
    d = valid_request()
    d["time"]["end"] = "2012-06-23T15:09:00"  # 10 frames
    assert len(plan_frames(accepted(d), max_frames=10)) == 10


# ---------------------------------------------------------------------------
# camera


def _camera(**changes) -> dict:
    d = valid_request()
    for k, v in changes.items():
        if v is None:
            d["camera"].pop(k, None)
        else:
            d["camera"][k] = v
    return d


@pytest.mark.parametrize(
    "value, reason", [(0, "greater than 0"), (-10, "greater than 0"), (180, "less than 180"), (200, "less than 180")]
)
def test_hfov_bounds(value, reason):
    assert_names(_camera(hfov_deg=value), "camera.hfov_deg", reason)


@pytest.mark.parametrize("value", [0.01, 179.99])
def test_hfov_edges_accepted(value):
    accepted(_camera(hfov_deg=value))


@pytest.mark.parametrize(
    "changes",
    [
        {"sensor_width_mm": 36, "focal_length_mm": 18},
        {"sensor_width_mm": 36},
        {"focal_length_mm": 18},
    ],
)
def test_hfov_with_a_lens_rejected(changes):
    assert_names(_camera(**changes), "camera", "hfov_deg", "sensor_width_mm", "focal_length_mm", "not both")


@pytest.mark.parametrize(
    "changes",
    [
        {"hfov_deg": None, "sensor_width_mm": 36},
        {"hfov_deg": None, "focal_length_mm": 18},
        {"hfov_deg": None},
    ],
)
def test_lens_needs_sensor_and_focal(changes):
    assert_names(_camera(**changes), "camera", "sensor_width_mm", "focal_length_mm")


@pytest.mark.parametrize(
    "field, value, reason",
    [
        ("sensor_width_mm", 0, "greater than 0"),
        ("sensor_width_mm", -36, "greater than 0"),
        ("sensor_width_mm", 1000.1, "less than or equal to 1000"),
        ("focal_length_mm", 0, "greater than 0"),
        ("focal_length_mm", 10000.1, "less than or equal to 10000"),
    ],
)
def test_lens_bounds(field, value, reason):
    lens = {"hfov_deg": None, "sensor_width_mm": 36, "focal_length_mm": 18}
    lens[field] = value
    assert_names(_camera(**lens), f"camera.{field}", reason)


@pytest.mark.parametrize(
    "d_mm, f_mm, hfov",
    [
        (36, 18, 90.0),  # 2·atan(1) = 90°
        (36, 50, 2 * math.degrees(math.atan(0.36))),  # 39.5978°
        (23.5, 35, 2 * math.degrees(math.atan(23.5 / 70))),
        (2, math.sqrt(3), 60.0),  # atan(1/√3) = 30°
    ],
)
def test_hfov_from_sensor_and_focal(d_mm, f_mm, hfov):
    req = accepted(_camera(hfov_deg=None, sensor_width_mm=d_mm, focal_length_mm=f_mm))
    assert req.camera.hfov_deg is None
    assert req.camera.horizontal_fov_deg == pytest.approx(hfov, abs=1e-9)


def test_hfov_36_50_hand_value():
    req = accepted(_camera(hfov_deg=None, sensor_width_mm=36, focal_length_mm=50))
    assert req.camera.horizontal_fov_deg == pytest.approx(39.5977, abs=1e-4)


@pytest.mark.parametrize("field", ["width_px", "height_px"])
@pytest.mark.parametrize(
    "value, reason",
    [
        (0, "greater than or equal to 1"),
        (-64, "greater than or equal to 1"),
        (limits.MAX_IMAGE_SIDE_PX + 1, f"less than or equal to {limits.MAX_IMAGE_SIDE_PX}"),
        (64.5, "integer"),
        ("wide", "integer"),
    ],
)
def test_image_side_bounds(field, value, reason):
    assert_names(_camera(**{field: value}), f"camera.{field}", reason)


def test_total_pixels_bounded():
    side = limits.MAX_IMAGE_SIDE_PX
    assert side * side > limits.MAX_IMAGE_PIXELS
    assert_names(_camera(width_px=side, height_px=side), "camera", "width_px", "height_px", str(limits.MAX_IMAGE_PIXELS))


def test_total_pixels_at_the_limit_accepted():
    side = limits.MAX_IMAGE_SIDE_PX
    accepted(_camera(width_px=side, height_px=limits.MAX_IMAGE_PIXELS // side))


@pytest.mark.parametrize(
    "position, look_at", [([2.0, -3.0, 1.6], [2.0, -3.0, 1.6]), ([5000.0, 1.0, 10.0], [5000.0, 1.0, 10.0])]
)
def test_camera_cannot_look_at_itself(position, look_at):
    assert_names(_camera(position_m=position, look_at_m=look_at), "camera", "look_at_m", "position_m")


@pytest.mark.parametrize("up", [[0, 0, 0], [0.0, -0.0, 0.0]])
def test_up_zero_vector_rejected(up):
    assert_names(_camera(up_m=up), "camera.up_m", "zero vector")


@pytest.mark.parametrize("up", [[0, 0, 1], [0, 1, 0], [0, 0, 5]])
def test_up_accepted_even_along_the_view(up):
    # parallel to the view direction is allowed: the image's top then points north
    accepted(_camera(up_m=up))
    accepted(_camera(position_m=[0, 0, 10], look_at_m=[0, 0, 0], up_m=up))


@pytest.mark.parametrize("z", [0.0, -0.5, -100.0])
def test_camera_at_or_below_the_ground(z):
    assert_names(_camera(position_m=[2.0, -3.0, z]), "camera.position_m", "above the ground")


def test_camera_below_a_raised_ground():
    d = valid_request()
    d["scene"]["ground"]["z_m"] = 2.0  # camera at 1.6
    assert_names(d, "camera.position_m", "above the ground")
    d["scene"]["ground"]["z_m"] = -2.0
    d["camera"]["position_m"] = [2.0, -3.0, -1.0]
    accepted(d)


@pytest.mark.parametrize("field", ["position_m", "look_at_m", "up_m"])
@pytest.mark.parametrize(
    "value, reason",
    [
        ([1.0, 2.0], "at least 3 items"),
        ([1.0, 2.0, 3.0, 4.0], "at most 3 items"),
        ([], "at least 3 items"),
        (1.0, "valid list"),
        ([1.0, "x", 3.0], "valid number"),
    ],
)
def test_vector_shape(field, value, reason):
    lines = errors(_camera(**{field: value}))
    assert any(split(line)[0].startswith(f"camera.{field}") and reason in line for line in lines), lines


@pytest.mark.parametrize("field", ["position_m", "look_at_m", "up_m"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
def test_vector_not_finite_python_floats(field, bad):
    v = [0.5, 0.5, 2.0]
    v[1] = bad
    lines = errors(_camera(**{field: v}))
    assert any(split(line)[0] in (f"camera.{field}", f"camera.{field}.1") and "finite" in line for line in lines), lines


@pytest.mark.parametrize(
    "path, loc",
    [
        (("camera", "position_m", 0), "camera.position_m.0"),
        (("camera", "hfov_deg"), "camera.hfov_deg"),
        (("location", "latitude_deg"), "location.latitude_deg"),
        (("time", "step_s"), "time.step_s"),
        (("scene", "ground", "color", 1), "scene.ground.color.1"),
        (("scene", "objects", 0, "radius_m"), "scene.objects.0.cylinder.radius_m"),
    ],
)
@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_json_tokens_rejected(path, loc, token):
    d = valid_request()
    target = d
    for p in path[:-1]:
        target = target[p]
    target[path[-1]] = "@@BAD@@"
    text = json.dumps(d).replace('"@@BAD@@"', token)
    assert token in text
    with pytest.raises(ValidationError) as info:
        JobRequest.model_validate_json(text)
    lines = format_validation_errors(info.value)
    assert any(split(line)[0] == loc for line in lines), lines


def test_json_nan_in_a_vector_rejected():
    text = json.dumps(valid_request()).replace("[2.0, -3.0, 1.6]", "[NaN, -3.0, 1.6]")
    assert "NaN" in text
    with pytest.raises(ValidationError) as info:
        JobRequest.model_validate_json(text)
    assert "camera.position_m.0: Input should be a finite number" in format_validation_errors(info.value)


@pytest.mark.parametrize("coord", [limits.MAX_SCENE_EXTENT_M * 1.01, -limits.MAX_SCENE_EXTENT_M * 2])
def test_coordinates_within_the_scene_extent(coord):
    assert_names(_camera(look_at_m=[coord, 0.0, 0.3]), "camera.look_at_m", "within")
    assert_names(with_object(obj("sphere", center_m=[0, coord, 1])), "scene.objects.1.sphere.center_m", "within")


# ---------------------------------------------------------------------------
# scene: colours, sizes, objects


@pytest.mark.parametrize(
    "value, loc, reason",
    [
        ([1.1, 0.5, 0.5], ".0", "less than or equal to 1"),
        ([0.5, -0.01, 0.5], ".1", "greater than or equal to 0"),
        ([0.5, 0.5, 255], ".2", "less than or equal to 1"),
        ([0.5, 0.5], "", "at least 3 items"),
        ([0.5, 0.5, 0.5, 1.0], "", "at most 3 items"),
        ("red", "", "valid list"),
    ],
)
@pytest.mark.parametrize(
    "where, prefix",
    [
        ("ground", "scene.ground.color"),
        ("cylinder", "scene.objects.1.cylinder.color"),
        ("box", "scene.objects.1.box.color"),
        ("trunk", "scene.objects.1.tree.trunk_color"),
        ("crown", "scene.objects.1.tree.crown_color"),
    ],
)
def test_colours(value, loc, reason, where, prefix):
    if where == "ground":
        d = valid_request()
        d["scene"]["ground"]["color"] = value
    elif where == "trunk":
        d = with_object(obj("tree", trunk_color=value))
    elif where == "crown":
        d = with_object(obj("tree", crown_color=value))
    else:
        d = with_object(obj(where, color=value))
    assert_names(d, prefix + loc, reason)


@pytest.mark.parametrize("value", [[0, 0, 0], [1, 1, 1]])
def test_colour_edges_accepted(value):
    d = with_object(obj("box", color=value))
    d["scene"]["ground"]["color"] = value
    accepted(d)


@pytest.mark.parametrize(
    "kind, field",
    [
        ("cylinder", "radius_m"),
        ("cylinder", "height_m"),
        ("sphere", "radius_m"),
        ("cone", "radius_m"),
        ("cone", "height_m"),
        ("prism", "height_m"),
        ("tree", "trunk_radius_m"),
        ("tree", "trunk_height_m"),
        ("tree", "crown_radius_m"),
        ("tree", "crown_height_m"),
    ],
)
@pytest.mark.parametrize("value", [0, -1.0, limits.MIN_OBJECT_SIZE_M])
def test_non_positive_sizes(kind, field, value):
    assert_names(with_object(obj(kind, **{field: value})), f"scene.objects.1.{kind}.{field}", "greater than")


@pytest.mark.parametrize("kind, field", [("cylinder", "radius_m"), ("sphere", "radius_m"), ("tree", "crown_height_m")])
def test_too_large_sizes(kind, field):
    d = with_object(obj(kind, **{field: limits.MAX_SCENE_EXTENT_M * 2}))
    assert_names(d, f"scene.objects.1.{kind}.{field}", "less than or equal to")


@pytest.mark.parametrize(
    "size, loc, reason",
    [
        ([1, 0, 1], ".1", "greater than"),
        ([1, 1, -2], ".2", "greater than"),
        ([1, 1], "", "at least 3 items"),
        ([1, 1, 1, 1], "", "at most 3 items"),
    ],
)
def test_box_size(size, loc, reason):
    assert_names(with_object(obj("box", size_m=size)), "scene.objects.1.box.size_m" + loc, reason)


@pytest.mark.parametrize(
    "yaw, reason", [(360.5, "less than or equal to 360"), (-361, "greater than or equal to -360"), (1e9, "less")]
)
def test_box_yaw_out_of_range(yaw, reason):
    assert_names(with_object(obj("box", yaw_deg=yaw)), "scene.objects.1.box.yaw_deg", reason)


@pytest.mark.parametrize("yaw", [-360, -90, 0, 359.9, 360])
def test_box_yaw_accepted(yaw):
    accepted(with_object(obj("box", yaw_deg=yaw)))


def test_cone_top_radius_not_negative():
    assert_names(with_object(obj("cone", top_radius_m=-0.1)), "scene.objects.1.cone.top_radius_m", "greater than or equal to 0")
    accepted(with_object(obj("cone", top_radius_m=0)))


def test_tree_crown_shape():
    assert_names(with_object(obj("tree", crown_shape="palm")), "scene.objects.1.tree.crown_shape", "ellipsoid", "cone")


@pytest.mark.parametrize("z", [limits.MAX_SCENE_EXTENT_M * 1.5, -limits.MAX_SCENE_EXTENT_M * 1.5])
def test_ground_and_prism_base_heights_bounded(z):
    d = valid_request()
    d["scene"]["ground"]["z_m"] = z
    assert_names(d, "scene.ground.z_m")
    assert_names(with_object(obj("prism", base_z_m=z)), "scene.objects.1.prism.base_z_m")


FOOTPRINT = "scene.objects.1.prism.footprint_m"


@pytest.mark.parametrize(
    "footprint, reason",
    [
        ([[0, 0], [1, 0]], "at least 3 items"),
        ([], "at least 3 items"),
        ([[0, 0], [1, 0], [0, 0]], "at least 3 distinct vertices"),  # closed, but only 2 vertices
        ([[0, 0], [1, 0], [1, 0], [0, 1]], "must not repeat"),
        ([[0, 0], [1, 0], [1, 1], [0, 1], [1, 0]], "must not repeat"),
        ([[0, 0], [1, 0], [2, 0]], "zero area"),
        ([[0, 0], [1, 1], [2, 2], [3, 3]], "zero area"),
        ([[0, 0], [1, 1], [1, 0], [0, 1]], "zero area"),  # symmetric bow-tie: its signed areas cancel
        ([[0, 0], [2, 2], [2, 0], [0, 1]], "cross"),  # asymmetric bow-tie
        ([[0, 0], [4, 0], [4, 4], [0, 4], [3, -1]], "cross"),  # edge back through the square
        ([[0, 0], [2, 2], [2, 0], [0, 1], [0, 0]], "cross"),  # bow-tie given closed
    ],
)
def test_prism_footprint_rules(footprint, reason):
    assert_names(with_object(obj("prism", footprint_m=footprint)), FOOTPRINT, reason)


@pytest.mark.parametrize(
    "footprint, loc, reason",
    [
        ([[0, 0], [1, 0, 0], [0, 1]], FOOTPRINT + ".1", "at most 2 items"),
        ([[0, 0], [1], [0, 1]], FOOTPRINT + ".1", "at least 2 items"),
        ([[0, 0], [float("nan"), 0], [0, 1]], FOOTPRINT + ".1.0", "finite"),
        ([[0, 0], [float("inf"), 0], [0, 1]], FOOTPRINT + ".1.0", "finite"),
    ],
)
def test_prism_footprint_vertex_shape(footprint, loc, reason):
    assert_names(with_object(obj("prism", footprint_m=footprint)), loc, reason)


def test_prism_footprint_vertex_count_bounded():
    n = limits.MAX_PRISM_VERTICES + 1
    circle = [[math.cos(2 * math.pi * i / n), math.sin(2 * math.pi * i / n)] for i in range(n)]
    assert_names(with_object(obj("prism", footprint_m=circle)), FOOTPRINT, f"at most {limits.MAX_PRISM_VERTICES}")
    accepted(with_object(obj("prism", footprint_m=circle[:-1])))


L_SHAPE = [[0, 0], [4, 0], [4, 1], [1, 1], [1, 3], [0, 3]]


@pytest.mark.parametrize(
    "footprint",
    [
        L_SHAPE,  # concave, counter-clockwise
        L_SHAPE[::-1],  # clockwise
        L_SHAPE + [L_SHAPE[0]],  # closed: the repeated first vertex is dropped
        [[0, 0], [1, 0], [0, 1]],
        [[0, 0], [0.01, 0], [0, 0.01]],  # small
        [[1e5, 1e5], [1e5 + 10, 1e5], [1e5, 1e5 + 10]],  # far from the origin
    ],
)
def test_valid_footprints_accepted(footprint):
    req = accepted(with_object(obj("prism", footprint_m=footprint)))
    fp = req.scene.objects[1].footprint_m
    assert len(fp) == len(footprint) - (footprint[0] == footprint[-1])


@pytest.mark.parametrize(
    "footprint",
    [
        # a figure-eight: edge 3 ([3, 0] -> [0, 1.5]) crosses the path [0, 0] -> [3, 3] exactly at its vertex [1, 1]
        pytest.param([[0, 0], [1, 1], [3, 3], [3, 0], [0, 1.5]], id="bow-tie-crossing-at-a-vertex"),
        # edge 3 ([2, 0] -> [0, 0]) runs back over edge 0 ([0, 0] -> [4, 0]): edges overlap
        pytest.param([[0, 0], [4, 0], [4, 4], [2, 0]], id="edge-doubling-back-over-another"),
    ],
)
def test_non_simple_footprints_touching_at_a_vertex_rejected(footprint):
    """KNOWN BUG in Prism._simple_polygon (shadowgt/models.py): _segments_cross ignores
    every touching/collinear case (``0 not in (o1, o2, o3, o4)``), so a footprint whose
    edges cross through a vertex, or overlap, passes as a "simple polygon"."""
    d = with_object(obj("prism", footprint_m=footprint))
    try:
        JobRequest.model_validate(d)
    except ValidationError as e:
        assert any(split(line)[0] == FOOTPRINT for line in format_validation_errors(e))
        return
    assert False, f"BUG: the non-simple footprint {footprint} was accepted ({FOOTPRINT} should be rejected)"


def test_small_footprint_far_from_the_origin_accepted():
    """KNOWN BUG in Prism._simple_polygon (shadowgt/models.py): the zero-area tolerance is
    ``1e-12 * span**2`` with ``span`` the largest |coordinate|, i.e. the distance from the
    origin, not the polygon's size. A 0.25 m square post at UTM-like coordinates
    (400 km from the origin, 0.0625 m² of area) is rejected as "polygon has zero area"."""
    x0 = y0 = 400_000.0
    post = [[x0, y0], [x0 + 0.25, y0], [x0 + 0.25, y0 + 0.25], [x0, y0 + 0.25]]
    d = with_object(obj("prism", footprint_m=post))
    try:
        JobRequest.model_validate(d)
    except ValidationError as e:
        assert False, f"BUG: a 0.25 m square footprint at {x0:g} m was rejected: {format_validation_errors(e)}"


def test_too_many_objects():
    sphere = obj("sphere")
    d = valid_request()
    d["scene"]["objects"] = [dict(sphere) for _ in range(limits.MAX_OBJECTS_PER_SCENE + 1)]
    assert_names(d, "scene.objects", f"at most {limits.MAX_OBJECTS_PER_SCENE}")
    d["scene"]["objects"].pop()
    assert len(accepted(d).scene.objects) == limits.MAX_OBJECTS_PER_SCENE


def test_unknown_object_type_names_the_type():
    d = with_object({"type": "pyramid", "base_m": [0, 0, 0]})
    lines = assert_names(d, "scene.objects.1", "'pyramid'", "type")
    assert "box" in lines[0] and "tree" in lines[0]


def test_object_without_a_type():
    assert_names(with_object({"base_m": [0, 0, 0], "radius_m": 1}), "scene.objects.1", "'type'")


def test_object_missing_a_field():
    o = obj("cylinder")
    del o["height_m"]
    assert_names(with_object(o), "scene.objects.1.cylinder.height_m", "field required")


# ---------------------------------------------------------------------------
# output


@pytest.mark.parametrize("method", ["threshold", "Exact", "", None, 1])
def test_unknown_mask_method(method):
    d = valid_request()
    d["output"]["mask_method"] = method
    assert_names(d, "output.mask_method", "'exact' or 'difference'")


@pytest.mark.parametrize("method", [None, "exact"])
def test_threshold_only_with_difference(method):
    d = valid_request()
    if method is None:
        del d["output"]["mask_method"]  # the default, exact
    else:
        d["output"]["mask_method"] = method
    d["output"]["threshold"] = 0.1
    assert_names(d, "output", "threshold", "difference")


@pytest.mark.parametrize(
    "threshold, reason", [(0, "greater than 0"), (-0.1, "greater than 0"), (1.01, "less than or equal to 1"), (2, "less")]
)
def test_threshold_range(threshold, reason):
    d = valid_request()
    d["output"].update(mask_method="difference", threshold=threshold)
    assert_names(d, "output.threshold", reason)


@pytest.mark.parametrize("threshold", [1e-6, 0.5, 1.0, None])
def test_threshold_accepted(threshold):
    d = valid_request()
    d["output"].update(mask_method="difference", threshold=threshold)
    req = accepted(d)
    assert req.output.mask_method.value == "difference"
    assert req.output.threshold == threshold


def test_output_defaults():
    o = Output()
    assert o.mask_method.value == "exact"
    assert o.images is True
    assert o.threshold is None
    d = valid_request()
    del d["output"]
    req = accepted(d)
    assert req.output.mask_method.value == "exact" and req.output.images is True
    assert req.model_dump(mode="json")["output"]["mask_method"] == "exact"


# ---------------------------------------------------------------------------
# magnetic north


def _magnetic(start: str, end: str) -> dict:
    d = valid_request()
    d["location"]["north_reference"] = "magnetic"
    d["time"].update(start=start, end=end)
    return d


@pytest.mark.parametrize(
    "start, end, loc",
    [
        ("2005-06-23T15:00:00", "2005-06-23T20:00:00", "time.start"),
        ("2009-12-31T12:00:00", "2010-06-23T20:00:00", "time.start"),
        ("2029-12-30T12:00:00", "2030-01-02T12:00:00", "time.end"),
        ("2035-06-23T15:00:00", "2035-06-23T20:00:00", "time.start"),
    ],
)
def test_magnetic_north_outside_the_model_years(start, end, loc):
    assert_names(_magnetic(start, end), loc, "World Magnetic Model")


def test_magnetic_north_inside_the_model_years():
    req = accepted(_magnetic("2012-06-23T15:00:00", "2012-06-23T20:00:00"))
    assert req.location.north_reference.value == "magnetic"
    # true north has no date limit
    d = valid_request()
    d["time"].update(start="2005-06-23T15:00:00", end="2005-06-23T20:00:00")
    accepted(d)


# ---------------------------------------------------------------------------
# the command line


def _bad_camera(d: dict) -> dict:
    d["camera"]["hfov_deg"] = 200
    return d


def _typo(d: dict) -> dict:
    d["scene"]["objects"][0]["heigth_m"] = 2.0
    return d


def _skipped(d: dict) -> dict:
    d["time"]["start"] = SKIPPED
    d["time"]["end"] = "2011-04-03T06:00:00"
    return d


@pytest.mark.parametrize("command", ["render", "sun"])
@pytest.mark.parametrize(
    "mutate, field",
    [
        (_bad_camera, "camera.hfov_deg"),
        (_typo, "scene.objects.0.cylinder.heigth_m"),
        (_skipped, "time.start"),
    ],
)
def test_cli_bad_request_exits_2_naming_the_field(tmp_path, capsys, command, mutate, field):
    path = tmp_path / "request.json"
    path.write_text(json.dumps(mutate(valid_request())), encoding="utf-8")
    out = tmp_path / "out"
    argv = ["render", str(path), "--out", str(out)] if command == "render" else ["sun", str(path)]
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == EXIT_BAD_REQUEST == 2
    err = capsys.readouterr().err
    assert field in err
    assert "not valid" in err
    assert not out.exists()  # nothing was rendered


@pytest.mark.parametrize("command", ["render", "sun"])
@pytest.mark.parametrize("text", ["{not json", "", '{"location": NaN'])
def test_cli_not_json_exits_2(tmp_path, capsys, command, text):
    path = tmp_path / "request.json"
    path.write_text(text, encoding="utf-8")
    argv = ["render", str(path), "--out", str(tmp_path / "out")] if command == "render" else ["sun", str(path)]
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert "not JSON" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["render", "sun"])
def test_cli_missing_file_exits_2(tmp_path, capsys, command):
    path = tmp_path / "nope.json"
    argv = ["render", str(path), "--out", str(tmp_path / "out")] if command == "render" else ["sun", str(path)]
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert "cannot read" in capsys.readouterr().err


def test_cli_json_nan_exits_2_naming_the_field(tmp_path, capsys):
    text = json.dumps(valid_request()).replace("[2.0, -3.0, 1.6]", "[NaN, -3.0, 1.6]")
    path = tmp_path / "request.json"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(SystemExit) as info:
        main(["sun", str(path)])
    assert info.value.code == 2
    assert "camera.position_m.0" in capsys.readouterr().err


def test_cli_too_many_frames_exits_2_naming_time(tmp_path, capsys):
    d = valid_request()
    # two weeks at 1 s: 1,209,601 time steps (under MAX_TIME_STEPS) but more frames than a job may have
    d["time"].update(start="2012-06-23T00:00:00", end="2012-07-07T00:00:00", step_s=1, daily_window=None, skip_night=False)
    accepted(d)
    path = tmp_path / "request.json"
    path.write_text(json.dumps(d), encoding="utf-8")
    with pytest.raises(SystemExit) as info:
        main(["sun", str(path)])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "time: " in err and str(limits.MAX_FRAMES_PER_JOB) in err
