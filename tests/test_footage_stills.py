"""Probing time-lapse stills written here with Pillow: EXIF times to the microsecond, order, DST, refusals.

The expected instants are computed from the EXIF fields as written (wall time, sub-second digits,
offset) with the standard library's arithmetic, independently of the probe's parsing.
"""

from __future__ import annotations

import zipfile
from datetime import datetime, timedelta, timezone

import numpy as np
import pytest

from shadowgt import settings as cfg
from shadowgt.footage import probe
from tests.footage_media import H, W, still, zip_of
from tests.test_footage_probe import refused


def ns(text: str, offset_h: float) -> int:
    """Nanoseconds UTC of a wall time ``YYYY-mm-dd HH:MM:SS.ffffff`` at ``offset_h`` hours from UTC."""
    t = datetime.strptime(text, "%Y-%m-%d %H:%M:%S.%f").replace(tzinfo=timezone(timedelta(hours=offset_h)))
    d = t - datetime(1970, 1, 1, tzinfo=timezone.utc)
    return (d.days * 86400 + d.seconds) * 10**9 + d.microseconds * 1000


def test_exif_times_with_subseconds_and_offsets_to_the_microsecond(tmp_path):
    # Named against time order, with two offsets: the frames follow the instants, not the names.
    files = {
        "a_late.jpg": still(2, date_time="2021:06:23 15:00:10", subsec="000007", offset="-05:00"),
        "b_first.jpg": still(0, date_time="2021:06:23 22:00:00", subsec="25", offset="+02:00"),
        "c_mid.png": still(1, "PNG", date_time="2021:06:23 20:00:05", subsec="5", offset="+00:00"),
    }
    info = probe(zip_of(tmp_path / "lapse.zip", files))
    assert (info.kind, info.frames, info.width_px, info.height_px) == ("stills", 3, W, H)
    assert info.time_source == "exif" and info.fps is None and info.warnings == ()
    assert info.index.names == ("b_first.jpg", "c_mid.png", "a_late.jpg")
    expected = [ns("2021-06-23 22:00:00.250000", 2), ns("2021-06-23 20:00:05.500000", 0),
                ns("2021-06-23 15:00:10.000007", -5)]
    assert info.time_utc_ns.tolist() == expected
    np.testing.assert_allclose(info.pts_s, (np.array(expected) - expected[0]) / 1e9, atol=1e-9)
    assert info.variable_frame_rate  # 5.25 s, then 5.000007 s apart... and 1 ms resolution


def test_start_shifts_exif_times_and_keeps_their_spacing(tmp_path):
    files = {f"{i}.jpg": still(i, date_time=f"2021:06:23 12:00:{10 * i:02d}", offset="+00:00") for i in range(3)}
    info = probe(zip_of(tmp_path / "s.zip", files), start="2021-06-23T12:00:01Z")
    assert info.time_source == "given"
    assert info.time_utc_ns.tolist() == [ns(f"2021-06-23 12:00:{1 + 10 * i:02d}.0", 0) for i in range(3)]


def test_stills_without_exif_are_timed_by_interval_in_name_order(tmp_path):
    files = {f"frame_{i}.tif": still(i, "TIFF") for i in (10, 2, 1)}  # natural order: 1, 2, 10
    path = zip_of(tmp_path / "tiffs.zip", files, compression=zipfile.ZIP_DEFLATED)
    with refused("interval_s", "give start and interval_s"):
        probe(path)
    with refused("start", "give start"):
        probe(path, interval_s=2.5)
    info = probe(path, start="2021-06-23T12:00:00Z", interval_s=2.5)
    assert info.index.names == ("frame_1.tif", "frame_2.tif", "frame_10.tif")
    assert info.time_source == "given" and not info.variable_frame_rate
    assert info.time_utc_ns.tolist() == [ns("2021-06-23 12:00:00.0", 0) + k * 2_500_000_000 for k in range(3)]


def test_a_folder_of_stills(tmp_path):
    d = tmp_path / "stills"
    d.mkdir()
    for i in range(3):
        (d / f"{i:03d}.jpg").write_bytes(still(i, date_time=f"2021:06:23 12:00:0{i}", offset="+00:00"))
    (d / ".DS_Store").write_bytes(b"\0junk")
    (d / "sub").mkdir()
    info = probe(d)
    assert info.frames == 3 and info.index.container == "folder"
    assert info.index.names == ("000.jpg", "001.jpg", "002.jpg")


def test_local_exif_times_use_the_timezone_and_warn(tmp_path):
    files = {f"{i}.jpg": still(i, date_time=f"2021:06:23 15:00:0{i}") for i in range(2)}
    path = zip_of(tmp_path / "local.zip", files)
    with refused("timezone", "OffsetTimeOriginal"):
        probe(path)
    info = probe(path, timezone="America/Mexico_City")  # no DST since 2022; in 2021 CDT (UTC−5)
    assert info.time_utc_ns.tolist() == [ns(f"2021-06-23 15:00:0{i}.0", -5) for i in range(2)]
    assert [w["loc"] for w in info.warnings] == [["timezone"]]
    assert "America/Mexico_City" in info.warnings[0]["msg"]


def test_stills_across_a_spring_dst_change(tmp_path):
    # Europe/Paris, 2021-03-28: 02:00 CET became 03:00 CEST. 01:30 and 03:30 are one hour apart.
    files = {"a.jpg": still(0, date_time="2021:03:28 01:30:00"), "b.jpg": still(1, date_time="2021:03:28 03:30:00")}
    info = probe(zip_of(tmp_path / "spring.zip", files), timezone="Europe/Paris")
    assert info.time_utc_ns.tolist() == [ns("2021-03-28 01:30:00.0", 1), ns("2021-03-28 03:30:00.0", 2)]
    assert info.pts_s.tolist() == [0.0, 3600.0]
    files["c.jpg"] = still(2, date_time="2021:03:28 02:30:00")  # never happened in Paris
    with refused("file", "c.jpg", "never happens"):
        probe(zip_of(tmp_path / "gap.zip", files), timezone="Europe/Paris")


def test_an_ambiguous_autumn_time_is_refused_by_name_unless_it_has_an_offset(tmp_path):
    # Europe/Paris, 2021-10-31: 03:00 CEST became 02:00 CET; 02:30 happened twice.
    files = {"a.jpg": still(0, date_time="2021:10:31 01:50:00"), "twice.jpg": still(1, date_time="2021:10:31 02:30:00")}
    with refused("file", "twice.jpg", "happens twice"):
        probe(zip_of(tmp_path / "fall.zip", files), timezone="Europe/Paris")
    files["twice.jpg"] = still(1, date_time="2021:10:31 02:30:00", offset="+01:00")  # the second one
    info = probe(zip_of(tmp_path / "fall2.zip", files), timezone="Europe/Paris")
    assert info.time_utc_ns.tolist() == [ns("2021-10-31 01:50:00.0", 2), ns("2021-10-31 02:30:00.0", 1)]
    assert info.pts_s[1] == 100 * 60.0


def test_a_still_without_exif_among_timed_ones_is_named(tmp_path):
    files = {"0.jpg": still(0, date_time="2021:06:23 12:00:00", offset="+00:00"), "odd.jpg": still(1)}
    with refused("file", "odd.jpg", "no EXIF DateTimeOriginal"):
        probe(zip_of(tmp_path / "mixed.zip", files))


def test_mixed_still_sizes_name_the_file(tmp_path):
    files = {"0.jpg": still(0, date_time="2021:06:23 12:00:00", offset="+00:00"),
             "big.jpg": still(1, size=(W + 16, H), date_time="2021:06:23 12:00:01", offset="+00:00")}
    with refused("file", "big.jpg", f"{W + 16}×{H}"):
        probe(zip_of(tmp_path / "sizes.zip", files))


def test_exif_orientation_turns_the_size(tmp_path):
    files = {f"{i}.jpg": still(i, date_time=f"2021:06:23 12:00:0{i}", offset="+00:00", orientation=6)
             for i in range(2)}
    info = probe(zip_of(tmp_path / "turned.zip", files))
    assert (info.width_px, info.height_px) == (H, W)


def test_zip_bombs_and_oversized_zips_are_refused(tmp_path, monkeypatch):
    bomb = tmp_path / "bomb.zip"
    with zipfile.ZipFile(bomb, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("0.png", b"\0" * (4 << 20))
    with refused("file", "0.png", "zip bomb"):
        probe(bomb)
    files = {f"{i}.jpg": still(i, date_time=f"2021:06:23 12:00:0{i}", offset="+00:00") for i in range(4)}
    path = zip_of(tmp_path / "four.zip", files)
    monkeypatch.setattr(cfg, "FOOTAGE_MAX_STILLS", 3)
    with refused("file", "at most 3 stills"):
        probe(path)
    monkeypatch.setattr(cfg, "FOOTAGE_MAX_STILLS", 10)
    monkeypatch.setattr(cfg, "FOOTAGE_MAX_STILLS_BYTES", 3 * len(files["0.jpg"]))
    with refused("file", "add up to more than"):
        probe(path)


def test_truncated_zips_and_stills_are_refused(tmp_path):
    files = {f"{i}.jpg": still(i, date_time=f"2021:06:23 12:00:0{i}", offset="+00:00") for i in range(3)}
    data = zip_of(tmp_path / "ok.zip", files).read_bytes()
    cut = tmp_path / "cut.zip"
    cut.write_bytes(data[: len(data) // 2])
    with refused("file", "not a readable zip"):
        probe(cut)
    whole = files["1.jpg"]
    files["1.jpg"] = whole[:-2]  # the header reads fine; the end-of-image marker is gone
    with refused("file", "1.jpg", "truncated"):
        probe(zip_of(tmp_path / "cutjpeg.zip", files))
    files["1.jpg"] = whole[:300]  # cut inside the EXIF block: Pillow stops on it
    with refused("file", "1.jpg", "truncated"):
        probe(zip_of(tmp_path / "cutjpeg2.zip", files))
    png = still(0, "PNG")
    with refused("file", "x.png", "truncated"):
        probe(zip_of(tmp_path / "cutpng.zip", {"x.png": png[:-20]}), start="2021-06-23T12:00:00Z", interval_s=1)


def test_other_members_are_refused_and_junk_is_skipped(tmp_path):
    good = {f"{i}.jpg": still(i, date_time=f"2021:06:23 12:00:0{i}", offset="+00:00") for i in range(2)}
    junk = {"__MACOSX/._0.jpg": b"\0\5\26\7", "sub/.DS_Store": b"x", "Thumbs.db": b"y", "dir/": b""}
    assert probe(zip_of(tmp_path / "junk.zip", {**good, **junk})).frames == 2
    with refused("file", "notes.txt", "not a still"):
        probe(zip_of(tmp_path / "notes.zip", {**good, "notes.txt": b"hello"}))
    with refused("file", "fake.jpg", "not a readable"):
        probe(zip_of(tmp_path / "fake.zip", {**good, "fake.jpg": b"not a jpeg at all"}))
    with refused("file", "no stills"):
        probe(zip_of(tmp_path / "empty.zip", junk))


def test_stills_take_no_speedup(tmp_path):
    path = zip_of(tmp_path / "s.zip", {"0.jpg": still(0, date_time="2021:06:23 12:00:00", offset="+00:00")})
    with refused("speedup", "stills"):
        probe(path, speedup=10)
