"""Probing real videos made here with PyAV: times to the nanosecond, rates, rotation, and every refusal.

The reference for each time is what was written: the container's ``creation_time`` plus the pts the
frames were given (integers in a known time base), times ``speedup``; nothing is read back through
the code under test to make the expectation.
"""

from __future__ import annotations

import pickle
from datetime import datetime, timezone
from fractions import Fraction

import numpy as np
import pandas as pd
import pytest

import shadowgt
from shadowgt import settings as cfg
from shadowgt.errors import FootageError
from shadowgt.footage import FootageInfo, probe
from tests.footage_media import write_video

T0_NS = int(datetime(2012, 6, 23, 20, 0, 3, tzinfo=timezone.utc).timestamp()) * 1_000_000_000
VFR_MS = [0, 100, 150, 400, 410, 900, 1200, 2000, 2050, 2051]


def refused(field: str, *words: str):
    """pytest.raises for a FootageError naming ``field`` whose message holds every word."""
    class _Check:
        def __enter__(self):
            self.ctx = pytest.raises(FootageError)
            self.info = self.ctx.__enter__()
            return self.info

        def __exit__(self, *exc):
            out = self.ctx.__exit__(*exc)
            e = self.info.value
            assert e.field == field, f"named {e.field!r}, not {field!r}: {e}"
            for w in words:
                assert w in e.msg, f"{w!r} not in {e.msg!r}"
            return out
    return _Check()


def test_mp4_times_are_creation_time_plus_pts(tmp_path):
    path = write_video(tmp_path / "cam.mp4", 30, rate=25)
    info = probe(path)
    assert (info.kind, info.frames, info.width_px, info.height_px) == ("video", 30, 64, 48)
    assert info.time_source == "container" and info.fps == 25.0 and not info.variable_frame_rate
    expected = T0_NS + np.arange(30) * 40_000_000  # 1/25 s
    assert info.time_utc_ns.tolist() == expected.tolist()
    table = info.table()
    assert list(table.columns) == ["frame", "pts_s", "time_utc"]
    assert table["time_utc"].dt.tz is not None
    assert (table["time_utc"].astype("int64").to_numpy() == expected).all()
    np.testing.assert_allclose(table["pts_s"], np.arange(30) / 25, rtol=0, atol=1e-12)
    assert info.document()["start_utc"] == "2012-06-23T20:00:03Z"
    assert info.document()["end_utc"] == "2012-06-23T20:00:04.160000Z"


def test_mkv_keeps_creation_microseconds_and_variable_pts(tmp_path):
    path = write_video(tmp_path / "vfr.mkv", len(VFR_MS), creation_time="2012-06-23T20:00:03.250001Z",
                       pts=VFR_MS, time_base=Fraction(1, 1000))
    info = probe(path)
    assert info.variable_frame_rate
    start = T0_NS + 250_001_000
    assert info.time_utc_ns.tolist() == [start + ms * 1_000_000 for ms in VFR_MS]
    assert info.fps == pytest.approx((len(VFR_MS) - 1) / 2.051)


def test_speedup_and_start_override(tmp_path):
    path = write_video(tmp_path / "lapse.mp4", 10, rate=25)
    info = probe(path, start="2012-06-23T15:00:00.000250-05:00", speedup=60)
    assert info.time_source == "given" and info.speedup == 60
    start = T0_NS - 3 * 1_000_000_000 + 250_000
    assert info.time_utc_ns.tolist() == [start + k * 2_400_000_000 for k in range(10)]  # 0.04 s × 60
    np.testing.assert_allclose(info.pts_s, np.arange(10) * 0.04, atol=1e-12)  # video time, not real time


def test_start_keeps_nanoseconds_and_the_options_probe_again(tmp_path):
    path = write_video(tmp_path / "cam.mp4", 3)
    t = pd.Timestamp("2012-06-23T20:00:03.123456789Z")
    info = probe(path, start=t, speedup=2)
    assert info.time_utc_ns[0] == t.value
    assert probe(path, start="2012-06-23T15:00:03.123456789-05:00").time_utc_ns[0] == t.value
    assert info.options["start"] == "2012-06-23T20:00:03.123456789Z"
    assert probe(path, **info.options).time_utc_ns.tolist() == info.time_utc_ns.tolist()


def test_naive_start_is_read_in_the_timezone(tmp_path):
    path = write_video(tmp_path / "cam.mp4", 3)
    info = probe(path, start="2012-06-23T15:00:03", timezone="America/Mexico_City")  # CDT, UTC−5
    assert info.time_utc_ns[0] == T0_NS
    with refused("start", "no UTC offset"):
        probe(path, start="2012-06-23T15:00:03")


def test_quicktime_creationdate_comes_first_and_keeps_its_offset(tmp_path):
    # Phones write com.apple.quicktime.creationdate (local time with its offset) beside creation_time.
    import av

    path = tmp_path / "phone.mov"
    with av.open(str(path), "w", options={"movflags": "use_metadata_tags"}) as out:
        out.metadata["com.apple.quicktime.creationdate"] = "2012-06-23T15:00:03-0500"
        out.metadata["creation_time"] = "2012-06-23T21:00:00Z"  # a clock an hour off: not used
        s = out.add_stream("mjpeg", rate=25)
        s.width, s.height, s.pix_fmt = 64, 48, "yuvj420p"
        for i in range(3):
            for p in s.encode(av.VideoFrame.from_ndarray(np.zeros((48, 64, 3), np.uint8), format="rgb24")):
                out.mux(p)
        for p in s.encode():
            out.mux(p)
    assert probe(path).time_utc_ns.tolist() == [T0_NS + k * 40_000_000 for k in range(3)]


def test_creation_times_without_an_offset_are_read_in_the_timezone():
    # An AVI's IDIT date is a camera's local time; FFmpeg hands it over without an offset.
    from zoneinfo import ZoneInfo

    from shadowgt.footage.times import container_instant

    assert container_instant("2012-06-23 15:00:03", ZoneInfo("America/Mexico_City")) == (T0_NS, True)
    assert container_instant("2012-06-23T20:00:03.000000Z", None) == (T0_NS, False)
    assert container_instant("1904-01-01T00:00:00Z", None) is None, "an unset clock"
    with refused("timezone", "no UTC offset"):
        container_instant("2012-06-23 15:00:03", None)


def test_avi_mjpeg_without_creation_time_needs_start(tmp_path):
    path = write_video(tmp_path / "cam.avi", 12, codec="mjpeg", pix_fmt="yuvj420p", creation_time=None)
    with refused("start", "give start"):
        probe(path)
    info = probe(path, start="2012-06-23T20:00:03Z")
    assert info.frames == 12 and info.time_utc_ns.tolist() == [T0_NS + k * 40_000_000 for k in range(12)]


@pytest.mark.parametrize("ext, codec", [("mov", "libx264"), ("webm", "libvpx-vp9")])
def test_mov_and_webm(tmp_path, ext, codec):
    info = probe(write_video(tmp_path / f"cam.{ext}", 8, codec=codec, options={"deadline": "realtime"}
                             if codec.startswith("libvpx") else {}))
    assert info.frames == 8 and info.time_utc_ns.tolist() == [T0_NS + k * 40_000_000 for k in range(8)]


def test_audio_streams_are_ignored(tmp_path):
    info = probe(write_video(tmp_path / "cam.mp4", 20, audio=True))
    assert info.frames == 20 and info.fps == 25.0 and info.warnings == ()


@pytest.mark.parametrize("degrees, turns", [(90, 90), (-90, 270), (180, 180)])
def test_a_quarter_turn_display_matrix_is_applied(tmp_path, degrees, turns):
    info = probe(write_video(tmp_path / "rot.mp4", 4, rotation=degrees))
    assert info.rotation_deg == turns
    assert (info.width_px, info.height_px) == ((48, 64) if turns in (90, 270) else (64, 48))


def test_other_display_matrices_are_refused(tmp_path):
    with refused("file", "not a quarter turn"):
        probe(write_video(tmp_path / "tilt.mp4", 4, rotation=30))
    with refused("file", "mirrors"):
        probe(write_video(tmp_path / "mirror.mp4", 4, rotation=0, hflip=True))


def test_out_of_order_pts_are_sorted_with_a_warning(tmp_path):
    # An intra-only codec (MJPEG) in MKV: any pts out of decode order is the file's, not the codec's.
    order = [0, 3, 1, 2, 5, 4, 7, 6, 8, 9]  # packet i is shown order[i]-th (ticks of 1/25 s before muxing)
    path = write_video(tmp_path / "shuffled.mkv", 10, codec="mjpeg", pix_fmt="yuvj420p",
                       packet_pts=lambda i, p: order[i] + 5)
    info = probe(path)
    assert info.index.reordered
    assert any("out of order" in w["msg"] for w in info.warnings)
    assert info.time_utc_ns.tolist() == [T0_NS + k * 40_000_000 for k in range(10)]
    assert info.index.decode_pos.tolist() == np.argsort(order).tolist()


def test_h264_b_frame_reordering_is_no_warning(tmp_path):
    info = probe(write_video(tmp_path / "b.mp4", 40, options={"bf": "3"}))
    assert not info.index.reordered and info.warnings == ()
    assert not np.array_equal(info.index.decode_pos, np.arange(40)), "the file has B-frames (decode order differs)"


def test_duplicate_pts_are_kept_with_a_warning(tmp_path):
    shown = [0, 1, 2, 2, 3]  # ticks of 1/25 s; an encoder takes no repeated pts, so the packets get them
    info = probe(write_video(tmp_path / "dup.mkv", 5, codec="mjpeg", pix_fmt="yuvj420p",
                             packet_pts=lambda i, p: shown[i] + 5))
    assert info.frames == 5 and any("share their pts" in w["msg"] for w in info.warnings)


@pytest.mark.parametrize("name, kw", [
    ("cut.mp4", {"container_options": {"movflags": "+faststart"}}),  # moov first: it opens, its frames end early
    ("cut.mkv", {}),
    ("cut.avi", {"codec": "mjpeg", "pix_fmt": "yuvj420p"}),
])
def test_truncated_videos_are_refused(tmp_path, name, kw):
    full = write_video(tmp_path / ("full" + name[3:]), 60, **kw)
    data = full.read_bytes()
    cut = tmp_path / name
    cut.write_bytes(data[: int(len(data) * 0.6)])
    start = "2012-06-23T20:00:03Z"  # the AVI has no creation time: the cut is refused before that is asked
    assert probe(full, start=start).frames == 60
    with refused("file", "truncated; upload it again"):
        probe(cut)


def test_a_truncated_mp4_without_its_index_is_refused(tmp_path):
    full = write_video(tmp_path / "full.mp4", 30)  # moov at the end: cut, it is gone
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(full.read_bytes()[:-200])
    with refused("file", "not a readable video"):
        probe(cut)


def test_unknown_and_corrupt_files_are_refused(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("hello world\n" * 100)
    with refused("file", "not a footage container"):
        probe(text)  # FFmpeg reads text as a "tty" video: refused by the container list
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    with refused("file", "not a readable video"):
        probe(junk)
    empty = tmp_path / "empty.mp4"
    empty.write_bytes(b"")
    with refused("file", "empty"):
        probe(empty)
    with refused("file", "does not exist"):
        probe(tmp_path / "missing.mp4")
    gif = tmp_path / "anim.gif"
    from PIL import Image

    Image.new("RGB", (8, 8)).save(gif)
    with refused("file", "not a footage container"):
        probe(gif)


def test_a_single_still_is_refused(tmp_path):
    from tests.footage_media import still

    p = tmp_path / "one.jpg"
    p.write_bytes(still(0))
    with refused("file", "zip"):
        probe(p)


def test_resolution_over_the_camera_limit_is_refused(tmp_path):
    wide = write_video(tmp_path / "wide.avi", 2, codec="mjpeg", pix_fmt="yuvj420p",
                       size=(cfg.MAX_IMAGE_SIDE_PX + 16, 16), creation_time=None)
    with refused("file", "camera limit"):
        probe(wide, start="2012-06-23T20:00:03Z")


def test_the_packets_read_are_bounded(tmp_path, monkeypatch):
    path = write_video(tmp_path / "cam.mp4", 30)
    monkeypatch.setattr(cfg, "FOOTAGE_MAX_VIDEO_FRAMES", 20)
    with refused("file", "more than 20 frames"):
        probe(path)


@pytest.mark.parametrize("kw, field", [
    ({"speedup": 0}, "speedup"), ({"speedup": float("nan")}, "speedup"), ({"speedup": "fast"}, "speedup"),
    ({"speedup": 1e9}, "speedup"), ({"interval_s": 2.0, "start": "2012-06-23T20:00:00Z"}, "interval_s"),
    ({"timezone": "Mars/Olympus_Mons"}, "timezone"), ({"start": "yesterday"}, "start"),
    ({"start": "1500-01-01T00:00:00Z"}, "start"), ({"start": 12}, "start"),
])
def test_bad_options_name_their_field(tmp_path, kw, field):
    path = write_video(tmp_path / "cam.mp4", 3)
    with refused(field):
        probe(path, **kw)


def test_the_answer_and_errors_survive_pickling(tmp_path):
    # The API runs the probe in a bounded subprocess and gets its answer (or error) back pickled.
    info = probe(write_video(tmp_path / "cam.mp4", 5))
    back = pickle.loads(pickle.dumps(info))
    assert isinstance(back, FootageInfo) and back.document() == info.document()
    assert back.time_utc_ns.tolist() == info.time_utc_ns.tolist()
    err = pickle.loads(pickle.dumps(FootageError("start", "give start")))
    assert (err.field, err.msg, err.loc) == ("start", "give start", ("start",))


def test_footage_times_is_public(tmp_path):
    path = write_video(tmp_path / "cam.mp4", 4)
    table = shadowgt.footage_times(path, start="2012-06-23T20:00:03Z", speedup=2.0)
    assert list(table.columns) == ["frame", "pts_s", "time_utc"]
    assert table["time_utc"].astype("int64").tolist() == [T0_NS + k * 80_000_000 for k in range(4)]
