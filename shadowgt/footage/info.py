"""What a probe learns about footage: :class:`FootageInfo`, its frame table, and the index decoding needs.

Everything here is plain picklable data (numpy arrays, pandas timestamps, tuples), so a probe can run
in a bounded subprocess and hand its answer back to the API.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np
import pandas as pd

from shadowgt import settings as cfg
from shadowgt.errors import FootageError


class FootageKind(str, Enum):
    """A video file, or stills (a zip or a folder of JPEG, PNG or TIFF images)."""

    video = "video"
    stills = "stills"


class TimeSource(str, Enum):
    """Where the frames' instants come from.

    ``container``: the video's ``creation_time`` (or QuickTime's ``creationdate``) plus each frame's
    presentation time; ``exif``: each still's ``DateTimeOriginal`` (+ ``SubSecTimeOriginal``,
    ``OffsetTimeOriginal``); ``given``: the caller's ``start`` (with ``interval_s`` for stills).
    """

    container = "container"
    exif = "exif"
    given = "given"


TABLE_COLUMNS = ("frame", "pts_s", "time_utc")
"""Columns of :meth:`FootageInfo.table` (and of ``shadowgt.footage_times``)."""


@dataclass(frozen=True)
class VideoIndex:
    """Where each frame of a video lies, in presentation order: what :mod:`shadowgt.footage.decode` seeks by.

    Attributes
    ----------
    format_name : str
        FFmpeg's demuxer name, e.g. ``"mov,mp4,m4a,3gp,3g2,mj2"``.
    stream_index : int
        The video stream decoded (the first that is not cover art).
    time_base : tuple of (int, int)
        Numerator and denominator of the stream's time base, seconds a pts tick.
    pts : ndarray of int64
        Each frame's presentation timestamp, in ticks, ascending (frame ``k`` is ``pts[k]``).
    keyframe : ndarray of bool
        Whether frame ``k`` is a keyframe (decoding may start there).
    decode_pos : ndarray of int64
        Frame ``k``'s position in the file's decode (packet) order.
    reordered : bool
        Presentation order lies further than ``FOOTAGE_REORDER_WINDOW`` frames from decode order:
        such a video is decoded from its start, without seeking.
    rotation_deg : int
        Counter-clockwise quarter turns (0, 90, 180, 270) of the display matrix, applied on decoding.
    coded_width_px, coded_height_px : int
        The decoded pictures' size before the rotation.
    """

    format_name: str
    stream_index: int
    time_base: tuple[int, int]
    pts: np.ndarray
    keyframe: np.ndarray
    decode_pos: np.ndarray
    reordered: bool
    rotation_deg: int
    coded_width_px: int
    coded_height_px: int


@dataclass(frozen=True)
class StillsIndex:
    """The stills in frame order: ``names[k]`` is frame ``k``.

    Attributes
    ----------
    container : str
        ``"zip"`` (``names`` are members) or ``"folder"`` (``names`` are file names in it).
    names : tuple of str
    """

    container: str
    names: tuple[str, ...]


@dataclass(frozen=True)
class FootageInfo:
    """A probe's answer: the footage's kind, size, clock and frame table.

    Attributes
    ----------
    kind : FootageKind
    frames : int
        Frames in the footage (video frames, or stills).
    width_px, height_px : int
        Size of every frame as decoded, after the video's display rotation (or each still's EXIF
        orientation) is applied.
    start_utc, end_utc : pandas.Timestamp
        Instants of the first and last frames, UTC.
    time_source : TimeSource
    fps : float or None
        A video's mean frame rate, frames a second of video time (before ``speedup``): frames − 1
        over the first-to-last presentation span. None for stills and one-frame videos.
    variable_frame_rate : bool
        The intervals between presentation times differ by more than 1.5 ticks and 0.1 %.
    rotation_deg : int
        Counter-clockwise rotation of a video's display matrix, applied on decoding (0, 90, 180 or
        270); 0 for stills.
    warnings : tuple of dict
        ``{"loc": [field], "msg": ...}`` as the API's answers carry them.
    pts_s : ndarray of float64
        Each frame's presentation time from the first frame, seconds of video time (for stills:
        real seconds from the first still).
    time_utc_ns : ndarray of int64
        Each frame's instant, nanoseconds since 1970-01-01 UTC: ``start_utc + pts_s × speedup``.
    speedup : float
        Real seconds a second of video (1 for stills).
    options : dict
        The probe's options (``start`` as the UTC instant it named, to the nanosecond; ``speedup``,
        ``interval_s``, ``timezone``): ``probe(path, **info.options)`` probes the footage the same way.
    index : VideoIndex or StillsIndex
        What decoding needs.
    """

    kind: FootageKind
    frames: int
    width_px: int
    height_px: int
    start_utc: pd.Timestamp
    end_utc: pd.Timestamp
    time_source: TimeSource
    fps: float | None
    variable_frame_rate: bool
    rotation_deg: int
    warnings: tuple[dict, ...]
    pts_s: np.ndarray
    time_utc_ns: np.ndarray
    speedup: float
    options: dict = field(default_factory=dict)
    index: VideoIndex | StillsIndex | None = None

    def table(self) -> pd.DataFrame:
        """The frame table: ``frame`` (int), ``pts_s`` (float, s), ``time_utc`` (datetime64[ns, UTC])."""
        return pd.DataFrame({
            "frame": np.arange(self.frames, dtype=np.int64),
            "pts_s": np.asarray(self.pts_s, dtype=np.float64),
            "time_utc": pd.to_datetime(np.asarray(self.time_utc_ns, dtype=np.int64), unit="ns", utc=True),
        })

    def document(self) -> dict:
        """The JSON answer's fields (the API adds ``id``): times as ISO 8601 strings ending in ``Z``."""
        return {
            "kind": self.kind.value,
            "frames": self.frames,
            "width_px": self.width_px,
            "height_px": self.height_px,
            "start_utc": iso_utc(self.start_utc),
            "end_utc": iso_utc(self.end_utc),
            "time_source": self.time_source.value,
            "fps": self.fps,
            "variable_frame_rate": self.variable_frame_rate,
            "rotation_deg": self.rotation_deg,
            "warnings": [dict(w) for w in self.warnings],
        }


def iso_utc(t: pd.Timestamp) -> str:
    """``2012-06-23T20:00:03.250000Z``: the frame table's way of writing an instant."""
    return pd.Timestamp(t).tz_convert("UTC").isoformat().replace("+00:00", "Z")


def iso_ns(ns: int) -> str:
    """``2012-06-23T20:00:03.250000001Z``: an instant to the nanosecond (nanoseconds since 1970 UTC)."""
    return str(np.datetime64(int(ns), "ns")) + "Z"


def warning(field_name: str, msg: str) -> dict:
    """One warning in the API's shape."""
    return {"loc": [field_name], "msg": msg}


def is_variable(intervals, tick: float) -> bool:
    """Whether frame intervals (any unit) differ from their median by more than 1.5 ``tick`` and 0.1 %.

    A clock of ``tick`` resolution jitters a constant rate by one tick (30 frames/s in milliseconds
    is 33, 33, 34 ms), which is no variable rate.
    """
    d = np.asarray(intervals, dtype=np.float64)
    if d.size < 2:
        return False
    median = float(np.median(d))
    return bool(np.max(np.abs(d - median)) > max(1.5 * tick, 1e-3 * median))


def check_frame_size(width_px: int, height_px: int, what: str) -> None:
    """Refuse (``file``) frames larger than a camera may be: MAX_IMAGE_SIDE_PX a side, MAX_IMAGE_PIXELS in all.

    Truth is rendered at the footage's size, so footage a camera cannot have is refused at the probe.
    """
    if width_px < 1 or height_px < 1:
        raise FootageError("file", f"{what} has no pixels ({width_px}×{height_px})")
    if max(width_px, height_px) > cfg.MAX_IMAGE_SIDE_PX or width_px * height_px > cfg.MAX_IMAGE_PIXELS:
        raise FootageError("file", f"{what} is {width_px}×{height_px} px, over the camera limit ({cfg.MAX_IMAGE_SIDE_PX} "
                                   f"px a side, {cfg.MAX_IMAGE_PIXELS} px in all): scale the footage down first")
