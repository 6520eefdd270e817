"""Footage as an input: a fixed camera's video or time-lapse stills, timed by their own clock.

::

    from shadowgt.footage import probe, iter_frames, write_mp4
    info = probe("cam.mp4")                      # FootageInfo: size, clock, frame table, warnings
    info.table()                                 # DataFrame: frame, pts_s, time_utc
    for n, rgb in iter_frames("cam.mp4", range(0, info.frames, 300), info=info):
        ...                                      # one (h, w, 3) uint8 frame at a time
    write_mp4("overlay.mp4", frames, fps=10)     # H.264, yuv420p

Modules, one a noun: :mod:`~shadowgt.footage.probe` (what footage holds; ``footage_times``),
:mod:`~shadowgt.footage.times` (its clock), :mod:`~shadowgt.footage.stills` (time-lapse stills),
:mod:`~shadowgt.footage.decode` (frames by index), :mod:`~shadowgt.footage.video` (writing a video),
:mod:`~shadowgt.footage.archive` (a stills zip within bounds), :mod:`~shadowgt.footage.info` (the
probe's answer). PyAV is imported only when a video is opened. The rules are in
``docs/footage-input.md``.
"""

from shadowgt.errors import FootageError
from shadowgt.footage.decode import frame_png, iter_frames
from shadowgt.footage.info import TABLE_COLUMNS, FootageInfo, FootageKind, StillsIndex, TimeSource, VideoIndex
from shadowgt.footage.probe import footage_times, probe
from shadowgt.footage.video import write_mp4

__all__ = [
    "probe",
    "footage_times",
    "iter_frames",
    "frame_png",
    "write_mp4",
    "FootageInfo",
    "FootageKind",
    "TimeSource",
    "VideoIndex",
    "StillsIndex",
    "TABLE_COLUMNS",
    "FootageError",
]
