"""Probe footage: a video's container, clock and packet timestamps, or a set of stills' headers and EXIF.

A video is demuxed, never decoded, but for its first frame (which carries the display matrix and
shows the codec can be decoded here): probing an hour of 30 frames/s reads 108,000 packet headers
and their data from disk, bounded by ``FOOTAGE_MAX_VIDEO_FRAMES``. :func:`probe` is a plain function
of a path returning picklable data, so the API can run it in a bounded subprocess;
:func:`footage_times` is its frame table.

Rules (``docs/footage-input.md``):

* Frame ``k`` is the ``k``-th in presentation (pts) order. Its time is the container's
  ``creation_time`` (QuickTime's ``com.apple.quicktime.creationdate`` first, which keeps the
  offset), or ``start`` when given, plus ``(pts_k − pts_0) × time_base × speedup``.
* pts further out of order than the codec's reordering allows (any for an intra-only codec,
  ``FOOTAGE_REORDER_WINDOW`` frames for H.264 and the like) are sorted, with a warning; such a
  video is decoded from its start. Frames sharing a pts are kept in decode order, with a warning.
* A display matrix turning the picture by a quarter turn is applied (width and height swap for
  90° and 270°); any other angle, or a mirrored matrix, is refused.
* Audio, subtitle and cover-art streams are ignored; of several video streams the first is used.
"""

from __future__ import annotations

import math
from array import array
from fractions import Fraction
from os import PathLike
from pathlib import Path
from zoneinfo import ZoneInfo

import numpy as np
import pandas as pd

from shadowgt import settings as cfg
from shadowgt.errors import FootageError
from shadowgt.footage.info import (
    FootageInfo,
    FootageKind,
    TimeSource,
    VideoIndex,
    check_frame_size,
    is_variable,
    iso_ns,
    warning,
)
from shadowgt.footage.times import check_interval, check_speedup, check_timezone, container_instant, parse_start

VIDEO_FORMATS = {"mov,mp4,m4a,3gp,3g2,mj2": "MP4/MOV", "matroska,webm": "MKV/WebM", "avi": "AVI"}
"""FFmpeg demuxers read as footage, and what users call them."""
_ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")
_IMAGE_MAGIC = (b"\xff\xd8\xff", b"\x89PNG\r\n\x1a\n", b"II*\x00", b"MM\x00*")
_CREATION_KEYS = ("com.apple.quicktime.creationdate", "creation_time")
_FIRST_FRAME_PACKETS = 64
"""Packets fed to the decoder at most to get the first frame out (B-frame delays are a few)."""


def probe(path: str | PathLike, *, start=None, speedup: float = 1.0, interval_s: float | None = None,
          timezone: str | None = None) -> FootageInfo:
    """What a video or a set of stills holds, and when each frame was taken.

    Parameters
    ----------
    path : str or path-like
        A video (MP4, MOV, MKV, AVI, WebM), a zip of stills (JPEG, PNG, TIFF) or a folder of stills.
    start : str, datetime or pandas.Timestamp, optional
        The first frame's instant, ISO 8601 with an offset (without one it is read in ``timezone``).
        Overrides the container's ``creation_time`` or shifts the stills' EXIF times.
    speedup : float, default 1
        Videos: real seconds a second of video spans (a time-lapse played faster than shot).
    interval_s : float, optional
        Stills: seconds between stills, in file-name order from ``start``; EXIF times are ignored.
    timezone : str, optional
        IANA zone of EXIF (or AVI ``IDIT``) times without a UTC offset; a warning says it was used.

    Returns
    -------
    FootageInfo
        Kind, frames, size, first and last instants (UTC), time source, frame rate, rotation,
        warnings and the frame table (:meth:`FootageInfo.table`).

    Raises
    ------
    shadowgt.errors.FootageError
        Naming the field at fault (``file``, ``start``, ``speedup``, ``interval_s``, ``timezone``)
        and what to do: a corrupt or truncated file, an unknown container, a video with no time and
        no ``start``, mixed still sizes, a rotation that is no quarter turn, footage over the camera
        limit, a zip bomb, an ambiguous local time.
    """
    zone = check_timezone(timezone)
    start_ns = parse_start(start, zone)
    speedup = check_speedup(speedup)
    interval = check_interval(interval_s)
    options = {"start": None if start_ns is None else iso_ns(start_ns), "speedup": speedup, "interval_s": interval,
               "timezone": timezone}
    p = Path(path)
    kind = sniff(p)
    if kind == "image":
        raise FootageError("file", "a single still: put the stills in a zip (or, in Python, a folder)")
    if kind in ("zip", "folder"):
        if speedup != 1.0:
            raise FootageError("speedup", "speedup times a video's frames; stills are timed by EXIF or by "
                                          "start and interval_s")
        from shadowgt.footage.stills import probe_stills

        return probe_stills(p, start_ns=start_ns, interval_s=interval, zone=zone, options=options)
    if interval is not None:
        raise FootageError("interval_s", "interval_s times stills; for a time-lapse video give speedup (real "
                                         "seconds a second of video)")
    return _video_info(p, start_ns, speedup, zone, options)


BOUNDED_PRELOAD = ("numpy", "pandas", "av", "PIL.Image", "shadowgt.footage.probe", "shadowgt.footage.decode")
"""Modules the bounded processes' fork server imports once (when footage starts it)."""


def probe_bounded(path: str | PathLike, *, cpu_s: float = cfg.FOOTAGE_PROBE_CPU_S,
                  memory_bytes: int = cfg.FOOTAGE_PROBE_MEMORY_BYTES, timeout_s: float = cfg.FOOTAGE_PROBE_TIMEOUT_S,
                  **options) -> FootageInfo:
    """:func:`probe` in a bounded process (:func:`shadowgt.bounded.run_bounded`): what the API calls.

    The probe of a hostile file may cost what its author wants: run in a child with ``cpu_s``
    CPU seconds, ``memory_bytes`` of address space and ``timeout_s`` of wall-clock time, writing
    no file, it costs the API's interpreter nothing. ``options`` are :func:`probe`'s.

    Raises
    ------
    shadowgt.errors.FootageError
        As :func:`probe`; and naming ``file`` when the probe crashed (a decoder that aborts).
    shadowgt.errors.BoundedProcessError
        A bound was reached (the API's 413: the footage costs more to probe than an upload may).
    """
    from shadowgt.bounded import run_bounded
    from shadowgt.errors import BoundedProcessDied

    try:
        return run_bounded(probe, str(path), kwargs=options, cpu_s=cpu_s, memory_bytes=memory_bytes,
                           timeout_s=timeout_s, file_bytes=0, preload=BOUNDED_PRELOAD, what="probing the footage")
    except BoundedProcessDied as e:
        raise FootageError("file", f"the footage cannot be read: {e}") from None


def footage_times(path: str | PathLike, start=None, speedup: float = 1.0, interval_s: float | None = None,
                  timezone: str | None = None) -> pd.DataFrame:
    """The instant of every frame of a video or of a set of stills, at the footage's own clock.

    Parameters
    ----------
    path : str or path-like
        A video (MP4, MOV, MKV, AVI, WebM), a zip of stills (JPEG, PNG, TIFF) or a folder of stills.
    start : str, datetime or pandas.Timestamp, optional
        The first frame's instant (ISO 8601 with an offset), overriding the container's
        ``creation_time`` or the stills' EXIF times (whose spacing is kept).
    speedup : float, default 1
        Real seconds a second of video spans (a time-lapse video shot a frame every 2 s and played
        at 25 frames/s has speedup 50). Videos only.
    interval_s : float, optional
        Stills only: seconds between stills, taken in file-name order from ``start`` (EXIF ignored).
    timezone : str, optional
        IANA zone of EXIF (or AVI) times that carry no UTC offset; a warning says it was used.

    Returns
    -------
    pandas.DataFrame
        ``frame`` (0, 1, ...), ``pts_s`` (s of video time from the first frame; for stills, real
        seconds from the first) and ``time_utc`` (datetime64[ns, UTC]), in frame order.

    Raises
    ------
    shadowgt.errors.FootageError
        Naming the field at fault (``file``, ``start``, ``speedup``, ``interval_s``, ``timezone``).

    See Also
    --------
    shadowgt.footage.probe : the same, with the footage's size, rate, rotation and warnings.
    """
    return probe(path, start=start, speedup=speedup, interval_s=interval_s, timezone=timezone).table()


def sniff(path: Path) -> str:
    """``"folder"``, ``"zip"``, ``"image"`` (a single still) or ``"video"`` (anything else), by the first bytes."""
    if path.is_dir():
        return "folder"
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except FileNotFoundError:
        raise FootageError("file", f"{path} does not exist") from None
    except OSError as e:
        raise FootageError("file", f"{path} cannot be read ({e.strerror})") from None
    if not head:
        raise FootageError("file", "the file is empty")
    if head.startswith(_ZIP_MAGIC):
        return "zip"
    if head.startswith(_IMAGE_MAGIC):
        return "image"
    return "video"


def _video_info(path: Path, start_ns: int | None, speedup: float, zone: ZoneInfo | None, options: dict) -> FootageInfo:
    index, created, warnings = scan_video(path)
    if start_ns is not None:
        t0, source = start_ns, TimeSource.given
    else:
        t = container_instant(created, zone) if created else None
        if t is None:
            raise FootageError("start", "the video carries no creation time (creation_time): give start, the "
                                        "first frame's instant (ISO 8601 with an offset)")
        t0, source = t[0], TimeSource.container
        if t[1]:
            warnings.append(warning("timezone", f"the video's creation time {created} has no UTC offset: read as "
                                                f"local time in {zone.key}"))
    num, den = index.time_base
    ticks = index.pts - index.pts[0]
    pts_s = ticks * (num / den)
    # float64 nanoseconds stay within 1 ns of exact for ~100 days of footage at any speedup
    ns = t0 + np.rint(ticks * (num * 1e9 / den) * speedup).astype(np.int64)
    width, height = index.coded_width_px, index.coded_height_px
    if index.rotation_deg in (90, 270):
        width, height = height, width
    return FootageInfo(
        kind=FootageKind.video, frames=len(ns), width_px=width, height_px=height,
        start_utc=pd.Timestamp(int(ns[0]), unit="ns", tz="UTC"), end_utc=pd.Timestamp(int(ns[-1]), unit="ns", tz="UTC"),
        time_source=source, fps=float((len(ns) - 1) * den / (int(ticks[-1]) * num)) if ticks[-1] > 0 else None,
        variable_frame_rate=is_variable(np.diff(index.pts), 1.0), rotation_deg=index.rotation_deg,
        warnings=tuple(warnings), pts_s=pts_s, time_utc_ns=ns, speedup=speedup, options=options, index=index)


def _open(path: Path):
    import av

    try:
        container = av.open(str(path), metadata_errors="replace")
    except av.FFmpegError as e:
        raise FootageError("file", f"not a readable video (an unknown format, or truncated or corrupt: "
                                   f"{_ffmpeg_reason(e)}); use MP4, MOV, MKV, AVI or WebM") from None
    if container.format.name not in VIDEO_FORMATS:
        container.close()
        raise FootageError("file", f"{container.format.long_name or container.format.name} is not a footage "
                                   "container: use MP4, MOV, MKV, AVI or WebM (or a zip of JPEG, PNG or TIFF stills)")
    return container


def _ffmpeg_reason(e) -> str:
    return (getattr(e, "strerror", None) or str(e))[:160]


def _video_stream(container):
    import av

    streams = [s for s in container.streams.video if not s.disposition & av.stream.Disposition.attached_pic]
    if not streams:
        raise FootageError("file", "the file has no video stream")
    if streams[0].codec_context is None:
        raise FootageError("file", "the video's codec cannot be decoded here: re-encode it as H.264")
    return streams[0], len(streams)


def scan_video(path: str | PathLike) -> tuple[VideoIndex, str | None, list[dict]]:
    """A video's frame index, its creation-time text (None when it has none) and warnings; no times.

    Demuxes every packet of the video stream (no decoding) and decodes the first frame only.

    Raises
    ------
    FootageError
        Naming ``file``: unreadable, unknown container, no video stream, truncated, too many frames,
        frames without timestamps, a rotation that is no quarter turn.
    """
    import av

    path = Path(path)
    warnings: list[dict] = []
    with _open(path) as container:
        stream, n_video = _video_stream(container)
        if n_video > 1:
            warnings.append(warning("file", f"the file has {n_video} video streams: the first is used"))
        created = next((m[k] for k in _CREATION_KEYS for m in (container.metadata, stream.metadata) if m.get(k)), None)
        codec = stream.codec_context.codec
        window = 0 if codec.intra_only or not codec.reorder else cfg.FOOTAGE_REORDER_WINDOW
        try:
            pts, key, corrupt, discarded = _read_packets(container, stream)
        except av.FFmpegError as e:
            raise FootageError("file", f"the video is corrupt ({_ffmpeg_reason(e)})") from None
        _check_complete(container, stream, pts, len(pts) + discarded)
        time_base = stream.time_base
        coded = (stream.codec_context.width, stream.codec_context.height)
        stream_index, format_name = stream.index, container.format.name
    if corrupt:
        warnings.append(warning("file", f"{corrupt} frame(s) are flagged corrupt by the container"))
    rotation = first_frame_rotation(path, stream_index)
    check_frame_size(*(coded[::-1] if rotation in (90, 270) else coded), "the video")
    index, order_warnings = _index(pts, key, window, time_base, stream_index, format_name, rotation, coded)
    return index, created, warnings + order_warnings


def _read_packets(container, stream):
    """Decode-order pts (dts where a packet has none) and keyframe flags of every shown packet; how many
    are flagged corrupt, and how many are discarded (never shown)."""
    pts, key = array("q"), array("b")
    corrupt = discarded = 0
    for packet in container.demux(stream):
        p, d = packet.pts, packet.dts
        if p is None and d is None:
            if packet.size == 0:
                continue  # the flush packet demux ends with
            raise FootageError("file", f"frame {len(pts)} (in decode order) carries no timestamp: remux the video "
                                       "(ffmpeg -i IN -c copy OUT.mkv) or re-encode it")
        if len(pts) + discarded >= cfg.FOOTAGE_MAX_VIDEO_FRAMES:
            raise FootageError("file", f"the video has more than {cfg.FOOTAGE_MAX_VIDEO_FRAMES} frames: cut it into "
                                       "parts")
        if packet.is_discard:
            discarded += 1  # edit-list pre-roll: decoded, never shown
            continue
        pts.append(p if p is not None else d)
        key.append(packet.is_keyframe)
        corrupt += packet.is_corrupt
    if not pts:
        raise FootageError("file", "the video holds no frames (truncated or empty): upload it again, whole")
    return np.frombuffer(pts, np.int64).copy(), np.frombuffer(key, np.int8).astype(bool), corrupt, discarded


def _check_complete(container, stream, pts: np.ndarray, packets: int) -> None:
    """Refuse a video holding fewer frames than its header lists (MP4, AVI), or ending well before its
    declared duration (MKV, WebM): a truncated upload."""
    if stream.frames and packets < stream.frames:
        raise FootageError("file", f"the video holds {packets} of the {stream.frames} frames its header lists: it is "
                                   "truncated; upload it again, whole")
    declared = _declared_end_s(container, stream)
    if declared is None or len(pts) < 2:
        return
    tb = float(stream.time_base)
    step = float(np.median(np.diff(np.sort(pts)))) * tb
    declared_s, from_zero = declared
    shown_s = int(pts.max()) * tb + step if from_zero else (int(pts.max()) - int(pts.min())) * tb + step
    if declared_s - shown_s > max(2 * step, 0.05):
        raise FootageError("file", f"the video's frames end at {shown_s:.3f} s but it declares {declared_s:.3f} s: it "
                                   "is truncated; upload it again, whole")


def _declared_end_s(container, stream) -> tuple[float, bool] | None:
    """Where the video says it ends, s, and whether from time 0 (a Matroska track's DURATION tag) rather
    than from its first frame (the container's duration, used for a file with this stream alone)."""
    tag = stream.metadata.get("DURATION") or stream.metadata.get("duration")
    if tag:
        try:
            h, m, s = tag.split(":")
            return int(h) * 3600 + int(m) * 60 + float(s), True
        except ValueError:
            return None
    if stream.frames == 0 and len(container.streams) == 1 and container.duration:
        return container.duration / 1e6, False
    return None


def first_frame_rotation(path: Path, stream_index: int) -> int:
    """Decode the video's first frame: its display matrix as counter-clockwise quarter turns (0, 90, 180, 270).

    Raises
    ------
    FootageError
        Naming ``file``: the first frame cannot be decoded, or the matrix mirrors the picture or
        turns it by an angle that is no multiple of 90°.
    """
    import av
    from av.sidedata.sidedata import Type

    with _open(path) as container:
        stream = container.streams[stream_index]
        try:
            frame = None
            for i, packet in enumerate(container.demux(stream)):
                frames = stream.decode(packet)
                if frames or i >= _FIRST_FRAME_PACKETS:
                    frame = frames[0] if frames else None
                    break
        except av.FFmpegError as e:
            raise FootageError("file", f"the video's first frame cannot be decoded ({stream.codec_context.name}: "
                                       f"{_ffmpeg_reason(e)})") from None
        if frame is None:
            raise FootageError("file", f"no frame of the video could be decoded ({stream.codec_context.name})")
        matrix = frame.side_data.get(Type.DISPLAYMATRIX)
        return 0 if matrix is None else matrix_rotation(np.frombuffer(bytes(matrix), "=i4")[:9])


def matrix_rotation(m: np.ndarray) -> int:
    """FFmpeg's display matrix (9 int32, 16.16 fixed point) → counter-clockwise quarter turns in degrees.

    The angle is ``av_display_rotation_get``'s; a negative determinant is a mirror.
    """
    a, b, c, d = (float(v) / 65536 for v in (m[0], m[1], m[3], m[4]))
    if math.hypot(a, c) == 0 or math.hypot(b, d) == 0:
        return 0  # a singular matrix says nothing (FFmpeg's angle is NaN)
    if a * d - b * c < 0:
        raise FootageError("file", "the video's display matrix mirrors the picture: flip it (ffmpeg -vf hflip or "
                                   "vflip) and drop the matrix (-display_rotation 0), then upload it again")
    angle = -math.degrees(math.atan2(b / math.hypot(b, d), a / math.hypot(a, c)))
    quarter = round(angle / 90.0) * 90
    if abs(angle - quarter) > 0.5:
        raise FootageError("file", f"the video's display matrix turns the picture by {angle:.1f}°, not a quarter "
                                   "turn: rotate it upright (ffmpeg -vf rotate) and upload it again")
    return int(quarter % 360)


def _index(pts, key, window, time_base, stream_index, format_name, rotation, coded):
    """Presentation-order :class:`VideoIndex` from decode-order packets, and the ordering warnings."""
    warnings = []
    order = np.argsort(pts, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    displaced = int(np.max(np.abs(rank - np.arange(len(order))))) if len(order) else 0
    reordered = displaced > window
    if reordered:
        warnings.append(warning("file", f"the frames' pts are out of order (a frame lies up to {displaced} frames "
                                        "from its decode position): frames are numbered in pts order"))
    sorted_pts = pts[order]
    same = int(np.count_nonzero(np.diff(sorted_pts) == 0))
    if same:
        warnings.append(warning("file", f"{same} frame(s) share their pts with the one before (kept in decode "
                                        "order)"))
    tb = Fraction(time_base)
    return VideoIndex(format_name=format_name, stream_index=stream_index, time_base=(tb.numerator, tb.denominator),
                      pts=sorted_pts, keyframe=key[order], decode_pos=order,
                      reordered=bool(reordered), rotation_deg=rotation, coded_width_px=int(coded[0]),
                      coded_height_px=int(coded[1])), warnings
