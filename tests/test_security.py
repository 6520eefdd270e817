"""API keys, limits, hostile strings, and POV-Ray's sandbox."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from shadowgt.errors import SceneRejected
from shadowgt.request import JobRequest
from shadowgt.settings import Settings
from tests.conftest import make_request
from shadowgt.povray import PovrayRunner
from shadowgt.scene import Pass, batch_scene_text, prepare_scene


def app_client(redis_server, tmp_path, **settings):
    from service.app import create_app

    redis_server.client().flushall()
    s = Settings(REDIS_URL=redis_server.url, SHADOWGT_DATA_DIR=tmp_path / "data", **settings)
    return TestClient(create_app(s))


def test_api_keys_guard_every_endpoint_and_separate_jobs(redis_server, tmp_path):
    c = app_client(redis_server, tmp_path, SHADOWGT_API_KEYS="key-a, key-b")
    assert c.get("/healthz").status_code == 200
    for method, path in [("get", "/v1/jobs"), ("post", "/v1/jobs"), ("get", "/v1/jobs/0123456789abcdef0123456789abcdef"),
                         ("post", "/v1/sun"), ("delete", "/v1/jobs/0123456789abcdef0123456789abcdef")]:
        r = getattr(c, method)(path)
        assert r.status_code == 401, (method, path, r.status_code)
    assert c.get("/v1/jobs", headers={"X-API-Key": "key-c"}).status_code == 401
    a = {"X-API-Key": "key-a"}
    b = {"Authorization": "Bearer key-b"}
    job = c.post("/v1/jobs", json=make_request(), headers=a).json()
    assert c.get(job["status_url"], headers=a).status_code == 200
    for path in ["", "/frames", "/archive.zip", "/frames/0/mask.png"]:
        assert c.get(job["status_url"] + path, headers=b).status_code == 404
    assert c.delete(job["status_url"], headers=b).status_code == 404
    assert [j["id"] for j in c.get("/v1/jobs", headers=a).json()] == [job["id"]]
    assert c.get("/v1/jobs", headers=b).json() == []
    # Redis stores a digest of the key, never the key.
    raw = redis_server.client().hgetall(f"shadowgt:job:{job['id']}")
    assert b"key-a" not in b"".join(raw.values())


def test_body_size_limit_is_413_naming_the_limit(redis_server, tmp_path):
    c = app_client(redis_server, tmp_path, SHADOWGT_MAX_BODY_BYTES=2000)
    big = make_request()
    big["scene"]["objects"] = [dict(big["scene"]["objects"][0], base_m=[i, 0, 0]) for i in range(100)]
    r = c.post("/v1/jobs", json=big)
    assert r.status_code == 413 and "max_body_bytes" in r.json()["detail"]

    def chunks():
        body = json.dumps(big).encode()
        for i in range(0, len(body), 500):
            yield body[i : i + 500]

    r = c.post("/v1/jobs", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413
    assert c.post("/v1/jobs", json=make_request()).status_code == 202


def test_active_jobs_per_key_limit(redis_server, tmp_path):
    c = app_client(redis_server, tmp_path, SHADOWGT_MAX_ACTIVE_JOBS_PER_KEY=2)
    assert c.post("/v1/jobs", json=make_request()).status_code == 202
    assert c.post("/v1/jobs", json=make_request()).status_code == 202
    r = c.post("/v1/jobs", json=make_request())
    assert r.status_code == 422 and "max_active_jobs_per_key" in r.json()["detail"][0]["msg"]


@pytest.mark.parametrize("limit_case, loc", [
    (lambda r: r["camera"].update(width_px=4096, height_px=4096), ["body", "camera"]),
    (lambda r: r["scene"].update(objects=[r["scene"]["objects"][0]] * 5001), ["body", "scene", "objects"]),
    (lambda r: r["time"].update(start="2012-01-01T00:00:00", end="2012-06-01T00:00:00", step_s=10), ["body", "time"]),
])
def test_size_limits_are_422_naming_the_field(redis_server, tmp_path, limit_case, loc):
    c = app_client(redis_server, tmp_path)
    req = make_request()
    limit_case(req)
    r = c.post("/v1/jobs", json=req)
    assert r.status_code == 422 and loc in [e["loc"] for e in r.json()["detail"]]


HOSTILE = [
    '"; #fopen F "/etc/passwd" read',
    "} light_source { <0,0,0> } #declare",
    "../../../../etc/passwd",
    "Pre_Scene_Command=touch /tmp/pwned",
    "$(touch /tmp/pwned)",
    "America/Mexico_City\n#system",
]

STRING_FIELDS = [
    ("location", "timezone"), ("location", "north_reference"), ("time", "start"), ("time", "end"),
    ("output", "mask_method"), ("objects", "type"), ("objects", "crown_shape"), ("time", "daily_window"),
]


@pytest.mark.parametrize("section, field", STRING_FIELDS)
@pytest.mark.parametrize("payload", HOSTILE)
def test_hostile_strings_never_pass_validation(section, field, payload):
    req = make_request()
    if section == "objects":
        obj = {"type": "tree", "base_m": [0, 0, 0], "trunk_radius_m": 0.1, "trunk_height_m": 1, "crown_radius_m": 0.5,
               "crown_height_m": 1}
        obj[field] = payload
        req["scene"]["objects"] = [obj]
    elif field == "daily_window":
        req["time"]["daily_window"] = [payload, "17:00"]
    else:
        req[section][field] = payload
    with pytest.raises(Exception) as e:
        JobRequest.model_validate(req)
    assert "validation error" in str(e.value).lower()


def test_scene_text_carries_no_request_text():
    req = JobRequest.model_validate(make_request())
    text = batch_scene_text(prepare_scene(req), np.array([[0.3, 0.5, 0.8]]), [Pass.mask])
    # Only numbers and the templates' own words: no quote marks, no directives that touch files.
    assert '"' not in text
    for directive in ("#fopen", "#read", "#write", "#include", "#system"):
        assert directive not in text


@pytest.mark.parametrize("scene", [
    '#version 3.7;\n#fopen F "/tmp/shadowgt-escape.txt" write\n#write (F, "x")\n#fclose F\n',
    '#version 3.7;\n#fopen F "/etc/hostname" read\n#fclose F\n',
    '#version 3.7;\n#include "/etc/povray/3.7/povray.ini"\n',
])
def test_scene_text_outside_the_templates_is_never_run(scene, tmp_path, monkeypatch):
    """POV-Ray 3.7 does not apply povray.conf to #fopen, so foreign scene text must never reach it."""
    escape = Path("/tmp/shadowgt-escape.txt")
    escape.unlink(missing_ok=True)
    text = scene + 'camera { location <0,1,-3> look_at 0 } sphere { 0, 1 pigment { rgb 1 } }\n'
    spy = tmp_path / "ran"
    fake = tmp_path / "povray"
    fake.write_text(f"#!/bin/sh\ntouch {spy}\nexit 1\n")
    fake.chmod(0o755)
    with pytest.raises(SceneRejected):
        PovrayRunner(povray=str(fake)).render_batch(text, 1, 16, 12)
    assert not spy.exists() and not escape.exists()


def test_foreign_words_are_caught_even_without_quotes():
    from povtemplates import foreign_words

    assert foreign_words("#fopen F concat(chr(47), chr(116)) write") != []
    assert foreign_words("sphere { <1e-05, 2.5E+10, .5>, 1 }") == []
    req = JobRequest.model_validate(make_request(scene={"objects": [
        {"type": "tree", "base_m": [0, 0, 0], "trunk_radius_m": 0.1, "trunk_height_m": 1, "crown_radius_m": 0.5,
         "crown_height_m": 1, "crown_shape": "cone"},
        {"type": "prism", "footprint_m": [[1, 1], [2, 1], [2, 2]], "height_m": 1},
        {"type": "box", "center_m": [3, 0, 0.5], "size_m": [1, 1, 1], "yaw_deg": 1e-7},
        {"type": "sphere", "center_m": [0, 3, 1], "radius_m": 1e-5}]}))
    text = batch_scene_text(prepare_scene(req), np.array([[0.3, 0.5, 0.8]] * 3), [Pass.mask, Pass.image, Pass.shadowless])
    assert foreign_words(text) == []


def test_povray_conf_forbids_writing_images_outside_its_folder(tmp_path):
    """The shipped povray.conf does hold for POV-Ray's own output files."""
    import subprocess

    from importlib import resources

    work = tmp_path / "w"
    (work / ".povray" / "3.7").mkdir(parents=True)
    (work / ".povray" / "3.7" / "povray.conf").write_text(
        resources.files("povtemplates").joinpath("povray.conf").read_text())
    (work / "s.pov").write_text("camera { location <0,1,-3> look_at 0 } sphere { 0, 1 pigment { rgb 1 } }\n")
    outside = Path("/var/tmp") / f"shadowgt-conf-test-{tmp_path.name}.ppm"
    subprocess.run(["povray", "+Is.pov", f"+O{outside}", "+W8", "+H6", "-D", "-P", "-V", "-GA"], cwd=work,
                   env={"HOME": str(work), "PATH": "/usr/bin:/bin"}, capture_output=True, timeout=60)
    assert not outside.exists()
