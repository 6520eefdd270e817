"""Decoding real footage by frame number, and writing the overlay video.

Each encoded frame carries its number (``tests.footage_media.pattern``), so a decoded frame proves
which frame it is; pixels are compared with what was encoded by PSNR (lossy codecs) or exactly
(PNG). Seeking is checked by counting the pictures the decoder produced.
"""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from shadowgt.errors import FootageError
from shadowgt.footage import frame_png, iter_frames, probe, write_mp4
from shadowgt.footage.decode import _VideoDecoder
from shadowgt.footage.video import h264_encoder
from tests.footage_media import H, W, frame_number, pattern, psnr, still, write_video, zip_of

GOP20 = {"g": "20", "keyint_min": "20", "sc_threshold": "0", "crf": "12"}
"""x264 with a keyframe every 20 frames exactly (and B-frames, its default)."""


def numbers(path, wanted, **kw):
    return [(i, frame_number(rgb)) for i, rgb in iter_frames(path, wanted, **kw)]


@pytest.mark.parametrize("ext, codec, pix, opts", [
    ("mp4", "libx264", "yuv420p", GOP20),
    ("mkv", "libx264", "yuv420p", GOP20),
    ("webm", "libvpx-vp9", "yuv420p", {"g": "20", "deadline": "realtime", "crf": "10", "b": "0"}),
    ("avi", "mjpeg", "yuvj420p", {"q": "2"}),
])
def test_frames_decode_by_number_in_every_container(tmp_path, ext, codec, pix, opts):
    path = write_video(tmp_path / f"cam.{ext}", 120, codec=codec, pix_fmt=pix, options=opts)
    info = probe(path, start="2012-06-23T20:00:03Z")
    wanted = [0, 5, 19, 20, 21, 57, 58, 100, 119]
    assert numbers(path, wanted, info=info) == [(i, i) for i in wanted]
    assert numbers(path, [119, 3, 3, 60]) == [(3, 3), (60, 60), (119, 119)], "sorted, once each, no info needed"


def test_seeking_skips_the_frames_between_samples(tmp_path):
    path = write_video(tmp_path / "cam.mp4", 200, options=GOP20)
    info = probe(path)
    assert np.flatnonzero(info.index.keyframe).tolist() == list(range(0, 200, 20))
    sampled = _VideoDecoder(path, info.index)
    got = [(i, frame_number(sampled._to_rgb(sampled._frame(i)))) for i in (5, 150, 199)]
    sampled.container.close()
    assert got == [(5, 5), (150, 150), (199, 199)]
    # From the keyframes before: 0..5, 140..150, 180..199 (a B-frame straggler or two at most).
    assert sampled.pictures <= 6 + 11 + 20 + 2, sampled.pictures
    near = _VideoDecoder(path, info.index)
    list(near.frames([41, 42, 43]))
    assert near.pictures <= 4 + 3, "frames within a GOP are decoded forward, without seeking back"


def test_a_seek_that_lands_past_the_frame_steps_back(tmp_path):
    # A demuxer whose index is coarse lands after the wanted frame: stand-in, a seek sent two GOPs on.
    path = write_video(tmp_path / "cam.mkv", 120, options=GOP20)
    info = probe(path)

    class Overshooting(_VideoDecoder):
        landed = []

        def _seek(self, target):
            super()._seek(min(target + 40, 100) if target else 0)
            self.landed.append(target)

    d = Overshooting(path, info.index)
    assert [(i, frame_number(rgb)) for i, rgb in d.frames([50, 70])] == [(50, 50), (70, 70)]
    assert d.landed[:3] == [40, 20, 0], "stepped back a keyframe at a time, then from the start"


def test_decoded_pixels_match_what_was_encoded(tmp_path):
    lossless = write_video(tmp_path / "ll.mkv", 10, pix_fmt="yuv444p", options={"crf": "0", "preset": "ultrafast"})
    mjpeg = write_video(tmp_path / "q.avi", 10, codec="mjpeg", pix_fmt="yuvj444p", options={"q": "1"})
    for path, floor_db in ((lossless, 40.0), (mjpeg, 30.0)):
        for i, rgb in iter_frames(path, range(10)):
            assert rgb.shape == (H, W, 3) and rgb.dtype == np.uint8
            assert psnr(rgb, pattern(i)) > floor_db, (path.name, i, psnr(rgb, pattern(i)))


def test_variable_frame_rate_frames_decode_in_order(tmp_path):
    from fractions import Fraction

    from tests.test_footage_probe import VFR_MS

    path = write_video(tmp_path / "vfr.mkv", len(VFR_MS), pts=VFR_MS, time_base=Fraction(1, 1000), options=GOP20)
    assert numbers(path, range(len(VFR_MS))) == [(i, i) for i in range(len(VFR_MS))]


def test_out_of_order_pts_decode_by_presentation_order(tmp_path):
    order = [0, 3, 1, 2, 5, 4, 7, 6, 8, 9]
    path = write_video(tmp_path / "shuffled.mkv", 10, codec="mjpeg", pix_fmt="yuvj420p",
                       packet_pts=lambda i, p: order[i] + 5)
    shown = np.argsort(order).tolist()  # frame k is the packet shown k-th
    assert numbers(path, range(10)) == list(enumerate(shown))
    assert numbers(path, [7, 2]) == [(2, shown[2]), (7, shown[7])]


def test_frames_sharing_a_pts_decode_in_order(tmp_path):
    shown = [0, 1, 2, 2, 3]
    path = write_video(tmp_path / "dup.mkv", 5, codec="mjpeg", pix_fmt="yuvj420p",
                       packet_pts=lambda i, p: shown[i] + 5)
    assert numbers(path, range(5)) == [(i, i) for i in range(5)]


def test_the_display_rotation_is_applied(tmp_path):
    # Frame 1 has block 0 (rows 0–15, columns 0–7) white. Turned a quarter counter-clockwise, the
    # picture's left column becomes its bottom row: the block lies at rows W−8..W−1, columns 0–15.
    for degrees, where in ((90, np.s_[W - 8:W, 0:16]), (180, np.s_[H - 16:H, W - 8:W]), (270, np.s_[0:8, H - 16:H])):
        path = write_video(tmp_path / f"rot{degrees}.mp4", 3, rotation=degrees, options={"crf": "5"})
        (_, one), (_, two) = iter_frames(path, [1, 2])
        expected_shape = (W, H, 3) if degrees in (90, 270) else (H, W, 3)
        assert one.shape == expected_shape
        assert one[where].mean() > 200 and two[where].mean() < 60, degrees


def test_stills_decode_in_time_order_with_their_orientation(tmp_path):
    files = {
        "b.png": still(1, "PNG", date_time="2021:06:23 12:00:01", offset="+00:00"),
        "a.png": still(0, "PNG", date_time="2021:06:23 12:00:02", offset="+00:00"),
        "c.jpg": still(3, date_time="2021:06:23 12:00:03", offset="+00:00"),
    }
    path = zip_of(tmp_path / "s.zip", files)
    info = probe(path)
    frames = dict(iter_frames(path, [0, 1, 2], info=info))
    assert (frames[0] == pattern(1)).all() and (frames[1] == pattern(0)).all()  # PNG: exact
    assert psnr(frames[2], pattern(3)) > 30
    with pytest.raises(ValueError, match="info"):
        next(iter_frames(path, [0]))
    # Orientation 6: the camera was turned; shown upright the picture turns a quarter clockwise,
    # so the top-left block (frame 1's bit 0) lands top-right.
    turned = zip_of(tmp_path / "t.zip", {f"{i}.png": still(i, "PNG", date_time=f"2021:06:23 12:00:0{i}",
                                                            offset="+00:00", orientation=6) for i in (1, 2)})
    info = probe(turned)
    (_, one), (_, two) = iter_frames(turned, [0, 1], info=info)
    assert one.shape == (W, H, 3)
    assert one[0:8, H - 16:H].mean() > 200 and two[0:8, H - 16:H].mean() < 60


def test_frame_png_is_the_decoded_frame(tmp_path):
    path = write_video(tmp_path / "cam.mp4", 30, options=GOP20)
    png = frame_png(path, 23)
    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    (_, direct), = iter_frames(path, [23])
    assert (rgb == direct).all() and frame_number(rgb) == 23


def test_frame_numbers_outside_the_footage_are_refused(tmp_path):
    path = write_video(tmp_path / "cam.mp4", 5)
    with pytest.raises(IndexError, match="frame 5"):
        next(iter_frames(path, [5]))
    with pytest.raises(IndexError, match="frame -1"):
        next(iter_frames(path, [-1]))


def test_a_video_cut_after_its_probe_says_so(tmp_path):
    path = write_video(tmp_path / "cam.mkv", 60, options=GOP20)
    info = probe(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(FootageError, match="frame 59") as e:
        list(iter_frames(path, [2, 59], info=info))
    assert e.value.field == "file"


def test_write_mp4_plays_back_every_frame_with_odd_sides_padded(tmp_path):
    assert h264_encoder() == "libx264", "PyAV's wheel carries libx264"
    frames = [pattern(i, 63, 47) for i in range(24)]
    out = tmp_path / "overlay.mp4"
    assert write_mp4(out, iter(frames), fps=10, crf=10) == 24
    info = probe(out, start="2012-06-23T20:00:03Z")
    assert (info.frames, info.width_px, info.height_px, info.fps) == (24, 64, 48, 10.0)
    for i, rgb in iter_frames(out, range(24), info=info):
        assert frame_number(rgb) == i
        assert psnr(rgb[:47, :63], frames[i]) > 30
        assert np.abs(rgb[:47, 63].astype(int) - rgb[:47, 62].astype(int)).mean() < 8, "the pad repeats the edge"


def test_write_mp4_refuses_bad_input(tmp_path):
    with pytest.raises(ValueError, match="fps"):
        write_mp4(tmp_path / "a.mp4", [pattern(0)], fps=0)
    with pytest.raises(ValueError, match="no frames"):
        write_mp4(tmp_path / "b.mp4", [], fps=10)
    with pytest.raises(ValueError, match="one size"):
        write_mp4(tmp_path / "c.mp4", [pattern(0), pattern(1, 32, 32)], fps=10)
