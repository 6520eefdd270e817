"""A footage-timed job's overlays as a video: ``overlay.mp4``, and the same at another playback rate.

Each frame of a job timed by footage gets ``overlays/000000.png``, its cast shadows over the footage
frame it was rendered at (a kind of truth, :mod:`shadowgt.truth.overlay`). Once the job's frames are
done, :func:`write_overlay_video` encodes them into ``overlay.mp4`` (H.264 through
:func:`shadowgt.footage.write_mp4`), one video frame a job frame, at :func:`default_fps`;
:func:`remux_fps` copies it at another rate, re-timing its packets (nothing is decoded).
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

import numpy as np

from shadowgt.overlay import overlay_path

VIDEO_FILE = "overlay.mp4"
"""The job's overlay video, in its folder."""
MAX_DEFAULT_FPS = 30.0
MIN_DEFAULT_FPS = 1.0


def video_key(job_id: str) -> str:
    """The Redis hash of a footage-timed job's overlay video: ``status`` (queued, running, finished,
    failed), ``fps``, ``frames``, ``error``, ``finished_at`` (written by the worker)."""
    return f"shadowgt:job:{job_id}:video"


def default_fps(pts_s: np.ndarray) -> float:
    """The overlay video's playback rate by default: the sampled frames' mean rate in video time.

    Parameters
    ----------
    pts_s : numpy.ndarray
        The job's frames' footage ``pts_s`` (video seconds from the footage's first frame;
        stills: real seconds), ascending.

    Returns
    -------
    float
        (frames − 1) over their pts span, capped at 30 and raised to at least 1 frame/s (a
        time-lapse sampled every minute would play a frame a minute); 30 for one frame or no span.
    """
    pts = np.asarray(pts_s, dtype=np.float64)
    if len(pts) < 2 or not pts[-1] > pts[0]:
        return MAX_DEFAULT_FPS
    rate = (len(pts) - 1) / float(pts[-1] - pts[0])
    return float(min(MAX_DEFAULT_FPS, max(MIN_DEFAULT_FPS, rate)))


def overlay_frames(job_root: Path | str, count: int, size: tuple[int, int]) -> Iterable[np.ndarray]:
    """The job's overlays in frame order as RGB arrays; a frame without one (it failed) is black."""
    from PIL import Image

    w, h = size
    for i in range(count):
        path = overlay_path(job_root, i)
        if path.is_file():
            with Image.open(path) as im:
                yield np.asarray(im.convert("RGB"))
        else:
            yield np.zeros((h, w, 3), np.uint8)


def write_overlay_video(job_root: Path | str, count: int, size: tuple[int, int], fps: float,
                        out: Path | str | None = None) -> Path:
    """Encode the job's ``count`` overlays (``size`` = (width, height)) into an H.264 MP4 at ``fps``;
    written to a temporary name, then renamed (``overlay.mp4`` by default)."""
    import os

    from shadowgt.footage.video import write_mp4

    out = Path(job_root) / VIDEO_FILE if out is None else Path(out)
    tmp = out.with_name(f".{out.name}.part")
    write_mp4(tmp, overlay_frames(job_root, count, size), fps)
    os.replace(tmp, out)
    return out


def remux_fps(src: Path | str, dst: Path | str, fps: float) -> int:
    """Copy an MP4's video to ``dst`` playing at ``fps`` frames a second: its packets re-timed, not
    re-encoded (a demux and a mux, no decoding); packets copied.

    Raises
    ------
    ValueError
        ``fps`` out of (0, 240].
    """
    import math
    from fractions import Fraction

    import av

    from shadowgt.footage.video import MAX_FPS

    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise ValueError(f"fps: must be a number in (0, {MAX_FPS:g}], got {fps!r}")
    n = 0
    with av.open(str(src)) as inp:
        s_in = inp.streams.video[0]
        scale = Fraction(s_in.average_rate) / Fraction(fps).limit_denominator(1001)
        with av.open(str(dst), "w", format="mp4", options={"movflags": "+faststart"}) as out:
            s_out = out.add_stream_from_template(s_in)
            for packet in inp.demux(s_in):
                if packet.dts is None:  # the demuxer's flush packet
                    continue
                packet.pts = None if packet.pts is None else round(packet.pts * scale)
                packet.dts = round(packet.dts * scale)
                packet.duration = round((packet.duration or 0) * scale)
                packet.stream = s_out
                out.mux(packet)
                n += 1
    return n
