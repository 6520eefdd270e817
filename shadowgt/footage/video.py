"""Write a video of frames (truth over footage, say): H.264 in MP4 through PyAV, streaming.

H.264 in yuv420p plays in every browser; yuv420p needs even sides, so an odd width or height is
padded by one column or row that repeats the edge (the picture itself is untouched). Frames are
encoded as they come: memory holds one frame and the encoder's lookahead, whatever the length.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable
from fractions import Fraction
from os import PathLike

import numpy as np

H264_ENCODERS = ("libx264", "h264", "libopenh264")
"""Encoder names tried in order: PyAV's wheels carry libx264; other FFmpeg builds may name another."""
MAX_FPS = 240.0


def h264_encoder() -> str:
    """The first H.264 encoder this PyAV's FFmpeg has (:data:`H264_ENCODERS`); RuntimeError when none."""
    import av

    for name in H264_ENCODERS:
        try:
            av.codec.Codec(name, "w")
            return name
        except (av.FFmpegError, ValueError):
            continue
    raise RuntimeError(f"this FFmpeg (PyAV {av.__version__}) has no H.264 encoder ({', '.join(H264_ENCODERS)})")


def write_mp4(path: str | PathLike, frames: Iterable[np.ndarray], fps: float, *, crf: int = 20,
              preset: str = "veryfast") -> int:
    """Encode ``frames`` into an H.264 MP4 file at ``fps`` frames a second.

    Parameters
    ----------
    path : str or path-like
        The ``.mp4`` file to write (replaced when it exists).
    frames : iterable of ndarray
        (height, width, 3) uint8 RGB pictures, all of one size, consumed one at a time.
    fps : float
        Playback rate, frames a second, in (0, 240].
    crf : int, default 20
        x264's constant rate factor: 0 lossless, 18 visually lossless, 23 its default.
    preset : str, default "veryfast"
        x264's speed/size trade-off.

    Returns
    -------
    int
        Frames written.

    Raises
    ------
    ValueError
        ``fps`` out of range, a frame that is not (h, w, 3) uint8, or frames of different sizes.
    """
    import av

    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise ValueError(f"fps: must be a number in (0, {MAX_FPS:g}], got {fps!r}")
    rate = Fraction(fps).limit_denominator(1001)
    it = iter(frames)
    first = next(it, None)
    if first is None:
        raise ValueError("frames: no frames to write")
    first = _checked(first, None)
    size = first.shape[:2]
    encoder = h264_encoder()
    n = 0
    with av.open(str(path), "w", format="mp4", options={"movflags": "+faststart"}) as out:
        stream = out.add_stream(encoder, rate=rate, options=_options(encoder, crf, preset))
        stream.height, stream.width = size[0] + size[0] % 2, size[1] + size[1] % 2
        stream.pix_fmt = "yuv420p"
        for rgb in itertools.chain([first], it):
            frame = av.VideoFrame.from_ndarray(_even(_checked(rgb, size)), format="rgb24")
            for packet in stream.encode(frame):
                out.mux(packet)
            n += 1
        for packet in stream.encode():
            out.mux(packet)
    return n


def _options(encoder: str, crf: int, preset: str) -> dict:
    if encoder.startswith("libx264") or encoder == "h264":
        return {"crf": str(int(crf)), "preset": preset}
    return {}


def _checked(rgb, size) -> np.ndarray:
    a = np.asarray(rgb)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"a frame must be (height, width, 3) uint8 RGB, not {a.dtype} {a.shape}")
    if size is not None and a.shape[:2] != size:
        raise ValueError(f"frames must have one size: {a.shape[1]}×{a.shape[0]} after {size[1]}×{size[0]}")
    return a


def _even(a: np.ndarray) -> np.ndarray:
    h, w = a.shape[:2]
    if h % 2 or w % 2:
        a = np.pad(a, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
    return np.ascontiguousarray(a)
