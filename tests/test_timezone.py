"""Time zone at the coordinates (timezonefinder) and the warning when a request's zone disagrees.

Leuven (50.8798 N, 4.7005 E) is in Europe/Brussels; on 2012-06-23 that is UTC+2
(CEST) while America/Mexico_City is UTC−5 (CDT): 7 h apart, the issue's
"daylight" frames at 18:00. The references are IANA's offsets through
zoneinfo and the published zone of each place.
"""

from __future__ import annotations

import json
import subprocess
import sys
from datetime import datetime

import pytest
from fastapi.testclient import TestClient

from shadowgt.request import JobRequest, Location
from shadowgt.timezones import request_warnings, timezone_warnings, zone_at
from tests.conftest import make_request

LEUVEN = {"latitude_deg": 50.8798, "longitude_deg": 4.7005, "elevation_m": 20}
MID_ATLANTIC = {"latitude_deg": 35.0, "longitude_deg": -40.0, "elevation_m": 0}


def leuven(zone: str) -> dict:
    return make_request(location={**LEUVEN, "timezone": zone})


def test_zone_at_known_places():
    assert zone_at(50.8798, 4.7005) == "Europe/Brussels"
    assert zone_at(20.57, -100.37) == "America/Mexico_City"
    assert zone_at(-33.8688, 151.2093) == "Australia/Sydney"


def test_leuven_with_mexico_city_warns_naming_location_timezone():
    [w] = request_warnings(JobRequest.model_validate(leuven("America/Mexico_City")))
    assert w["loc"] == ["location", "timezone"]
    assert w["suggested"] == "Europe/Brussels"
    assert "UTC−05:00" in w["msg"] and "UTC+02:00" in w["msg"] and "7 h" in w["msg"]


@pytest.mark.parametrize("zone", ["Europe/Brussels", "Europe/Paris", "Europe/Amsterdam"])
def test_leuven_with_its_own_offset_has_no_warning(zone):
    # Names differ, offsets agree: the sun is right, nothing to warn about.
    assert request_warnings(JobRequest.model_validate(leuven(zone))) == []


def test_offset_is_compared_at_the_start():
    # London: UTC in January is right (GMT), but in June it is an hour off (BST).
    london = {"latitude_deg": 51.5074, "longitude_deg": -0.1278, "timezone": "UTC"}
    assert timezone_warnings(Location(**london), datetime(2012, 1, 15, 12)) == []
    [w] = timezone_warnings(Location(**london), datetime(2012, 6, 15, 12))
    assert w["suggested"] == "Europe/London"


def test_a_point_at_sea_gets_the_nautical_zone_or_none():
    name = zone_at(MID_ATLANTIC["latitude_deg"], MID_ATLANTIC["longitude_deg"])
    assert name in (None, "Etc/GMT+3", "Etc/GMT+2")  # 40° W: 2 h 40 min behind the sun
    # A nautical zone's own offset is no warning; a land zone far away is one, without error.
    assert timezone_warnings(Location(**MID_ATLANTIC, timezone=name or "UTC"), datetime(2012, 6, 23, 12)) == []
    ws = timezone_warnings(Location(**MID_ATLANTIC, timezone="Asia/Tokyo"), datetime(2012, 6, 23, 12))
    assert len(ws) == (1 if name else 0)


# --- the API and the CLI ----------------------------------------------------------------

@pytest.fixture()
def client(redis_server, tmp_path):
    from service.app import create_app
    from shadowgt.settings import Settings

    redis_server.client().flushall()
    return TestClient(create_app(Settings(REDIS_URL=redis_server.url, SHADOWGT_DATA_DIR=tmp_path / "data")))


def test_get_timezone(client):
    r = client.get("/v1/timezone", params={"latitude_deg": 50.8798, "longitude_deg": 4.7005})
    assert r.status_code == 200 and r.json()["timezone"] == "Europe/Brussels"
    r = client.get("/v1/timezone", params={"latitude_deg": 35.0, "longitude_deg": -40.0})
    assert r.status_code == 200


@pytest.mark.parametrize("params,field", [
    ({"latitude_deg": 91, "longitude_deg": 0}, "latitude_deg"),
    ({"latitude_deg": 0, "longitude_deg": -180.5}, "longitude_deg"),
    ({"latitude_deg": "nan", "longitude_deg": 0}, "latitude_deg"),
    ({"latitude_deg": 0, "longitude_deg": "1e309"}, "longitude_deg"),
    ({"latitude_deg": 0}, "longitude_deg"),
])
def test_get_timezone_bad_coordinates_are_422(client, params, field):
    r = client.get("/v1/timezone", params=params)
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == ["query", field]


def test_job_keeps_its_warnings(client):
    r = client.post("/v1/jobs", json=leuven("America/Mexico_City"))
    assert r.status_code == 202, r.text
    assert [w["loc"] for w in r.json()["warnings"]] == [["location", "timezone"]]
    job = client.get(r.json()["status_url"]).json()
    assert job["warnings"][0]["loc"] == ["location", "timezone"]
    assert job["warnings"][0]["suggested"] == "Europe/Brussels"
    r = client.post("/v1/jobs", json=leuven("Europe/Brussels"))
    assert r.json()["warnings"] == [] and client.get(r.json()["status_url"]).json()["warnings"] == []


def test_preview_answers_with_warnings(client):
    r = client.post("/v1/previews", json={"request": leuven("America/Mexico_City"), "frame_index": 0})
    assert r.status_code == 202, r.text
    assert r.json()["warnings"][0]["loc"] == ["request", "location", "timezone"]
    assert client.get(r.json()["status_url"]).json()["warnings"][0]["loc"] == ["request", "location", "timezone"]


def test_sun_answers_with_warnings_in_a_header(client):
    body = {"location": {**LEUVEN, "timezone": "America/Mexico_City"}, "time": "2012-06-23T15:00:00"}
    r = client.post("/v1/sun", json=body)
    assert r.status_code == 200 and isinstance(r.json(), list)
    [w] = json.loads(r.headers["X-Shadowgt-Warnings"])
    assert w["loc"] == ["location", "timezone"]
    body["location"]["timezone"] = "Europe/Brussels"
    assert "X-Shadowgt-Warnings" not in client.post("/v1/sun", json=body).headers


@pytest.mark.parametrize("command", ["sun", "render"])
def test_cli_prints_warnings_on_stderr(tmp_path, command):
    req = leuven("America/Mexico_City")
    req["time"] = {"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:00:00", "step_s": 60}
    path = tmp_path / "req.json"
    path.write_text(json.dumps(req))
    args = [sys.executable, "-m", "shadowgt.cli", command, str(path)] + (["--out", str(tmp_path / "o")] if command == "render" else [])
    r = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "warning: location.timezone:" in r.stderr and "Europe/Brussels" in r.stderr
    assert "warning" not in r.stdout
