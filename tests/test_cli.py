"""The command line, end to end with the real POV-Ray."""

from __future__ import annotations

import csv
import io
import json
import os
import subprocess
import sys

import numpy as np
from PIL import Image

from tests.conftest import make_request


def run_cli(*args, stdin=None):
    return subprocess.run([sys.executable, "-m", "shadowgt.cli", *args], capture_output=True, text=True, input=stdin,
                          timeout=300)


def test_render_writes_the_archive_layout(tmp_path):
    req = make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:04:00", "step_s": 60},
                       output={"mask_method": "exact", "images": True})
    path = tmp_path / "req.json"
    path.write_text(json.dumps(req))
    out = tmp_path / "out"
    r = run_cli("render", str(path), "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "5/5 frames" in r.stderr  # the progress bar
    for sub in ("masks", "images", "shadowless"):
        assert sorted(p.name for p in (out / sub).iterdir()) == [f"{i:06d}.png" for i in range(5)]
    m = Image.open(out / "masks" / "000000.png")
    assert m.mode == "L" and m.size == (128, 96)
    assert set(np.unique(np.asarray(m))) <= {0, 255}
    rows = list(csv.DictReader(open(out / "frames.csv")))
    assert [int(r["index"]) for r in rows] == list(range(5))
    assert {"time_utc", "time_local", "sun_azimuth_deg", "sun_elevation_deg", "sun_apparent_elevation_deg",
            "shadow_pixels", "status"} <= set(rows[0])
    assert all(r["status"] == "done" and int(r["shadow_pixels"]) > 0 for r in rows)
    assert json.loads((out / "request.json").read_text())["camera"]["width_px"] == 128


def test_mask_only_job_renders_no_images(tmp_path):
    req = make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:01:00", "step_s": 60},
                       output={"mask_method": "exact", "images": False})
    path = tmp_path / "req.json"
    path.write_text(json.dumps(req))
    r = run_cli("render", str(path), "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    assert not (tmp_path / "out" / "images").exists()
    assert len(list((tmp_path / "out" / "masks").iterdir())) == 2


def test_night_frames_get_empty_masks_without_rendering(tmp_path):
    req = make_request(time={"start": "2012-06-23T23:00:00", "end": "2012-06-23T23:02:00", "step_s": 60},
                       camera={**make_request()["camera"]}, )
    req["scene"]["objects"][0]["type"] = "cylinder"
    path = tmp_path / "req.json"
    path.write_text(json.dumps(req))
    r = run_cli("render", str(path), "--out", str(tmp_path / "out"), "--processes", "1")
    assert r.returncode == 0, r.stderr
    for p in (tmp_path / "out" / "masks").iterdir():
        assert not np.asarray(Image.open(p)).any()


def test_polar_night_is_a_clean_empty_result(tmp_path):
    req = make_request(location={"latitude_deg": 78.22, "longitude_deg": 15.65, "elevation_m": 10,
                                 "timezone": "Arctic/Longyearbyen"},
                       time={"start": "2021-12-21T00:00:00", "end": "2021-12-21T23:00:00", "step_s": 3600,
                             "skip_night": True})
    path = tmp_path / "req.json"
    path.write_text(json.dumps(req))
    r = run_cli("render", str(path), "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    assert "no frames" in r.stderr
    rows = list(csv.DictReader(open(tmp_path / "out" / "frames.csv")))
    assert rows == []


def test_sun_prints_the_frame_table(tmp_path):
    req = make_request(time={"start": "2011-10-30T00:00:00", "end": "2011-10-30T23:00:00", "step_s": 3600})
    r = run_cli("sun", "-", stdin=json.dumps(req))
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(io.StringIO(r.stdout)))
    assert len(rows) == 25
    assert list(rows[0])[:6] == ["index", "time_utc", "time_local", "sun_azimuth_deg", "sun_elevation_deg",
                                 "sun_apparent_elevation_deg"]


def test_bad_request_prints_the_field_and_exits_non_zero(tmp_path):
    req = make_request()
    req["scene"]["objects"][0]["heigth_m"] = 2.0
    req["camera"]["hfov_deg"] = 200
    path = tmp_path / "req.json"
    path.write_text(json.dumps(req))
    for cmd in (["render", str(path), "--out", str(tmp_path / "o")], ["sun", str(path)]):
        r = run_cli(*cmd)
        assert r.returncode == 2
        assert "camera.hfov_deg" in r.stderr and "heigth_m" in r.stderr


def test_api_and_worker_are_modules_of_their_own(tmp_path):
    """``shadowgt api`` and ``shadowgt worker`` become ``python -m service`` and ``python -m worker``
    (issue 20.3): same options, same exit statuses; ``shadowgt up`` starts those modules."""
    for module, option in (("service", "--port"), ("worker", "--queues")):
        r = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0 and option in r.stdout, r.stderr
    env = {k: v for k, v in os.environ.items() if k != "REDIS_URL"}
    r = subprocess.run([sys.executable, "-m", "shadowgt.cli", "worker"], capture_output=True, text=True, env=env,
                       timeout=120)
    assert r.returncode == 2 and "REDIS_URL is not set" in r.stderr, (r.returncode, r.stderr[-500:])
    r = run_cli("worker", "--queues", "render,renders")
    assert r.returncode == 2 and "preview, analysis, render" in r.stderr and "not renders" in r.stderr
