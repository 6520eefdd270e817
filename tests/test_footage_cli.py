"""``shadowgt footage probe``: the frame table as CSV, errors naming the option, and a lazy import."""

from __future__ import annotations

import csv
import io
import subprocess
import sys

from tests.footage_media import write_video


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "shadowgt.cli", *args], capture_output=True, text=True, timeout=120)


def test_probe_prints_the_frame_table(tmp_path):
    path = write_video(tmp_path / "cam.mp4", 5)
    r = run_cli("footage", "probe", str(path), "--speedup", "60")
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(io.StringIO(r.stdout)))
    assert [row["frame"] for row in rows] == ["0", "1", "2", "3", "4"]
    assert rows[1]["pts_s"] == "0.040000000"
    assert rows[1]["time_utc"] == "2012-06-23T20:00:05.400000000Z"  # 0.04 s × 60 after 20:00:03
    assert "video, 5 frames of 64×48" in r.stderr


def test_probe_errors_name_the_option(tmp_path):
    path = write_video(tmp_path / "cam.avi", 3, codec="mjpeg", pix_fmt="yuvj420p", creation_time=None)
    r = run_cli("footage", "probe", str(path))
    assert r.returncode == 2 and "--start: " in r.stderr and "give start" in r.stderr and r.stdout == ""
    r = run_cli("footage", "probe", str(path), "--start", "2012-06-23T20:00:03Z", "--interval-s", "2")
    assert r.returncode == 2 and "--interval-s: " in r.stderr


def test_the_command_line_does_not_load_the_footage_package():
    # `shadowgt --help` and every other command start as fast as before: the footage package loads
    # with `footage probe` (or shadowgt.footage_times), PyAV with a video.
    code = ("import sys, shadowgt.cli; shadowgt.cli.build_parser(); before = 'shadowgt.footage' in sys.modules; "
            "from shadowgt import footage_times; print(before, 'av' in sys.modules, footage_times.__module__)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.stdout.split() == ["False", "False", "shadowgt.footage.probe"], r.stderr
