"""Time-lapse stills (JPEG, PNG, TIFF) in a zip or a folder: their headers, EXIF times, order and pixels.

A probe reads each still's bytes once (bounded: the zip's rules, or the same sizes for a folder),
parses its header and EXIF with Pillow and decodes no pixels. A JPEG or PNG without its end marker,
or a TIFF whose strips run past its end, is refused as truncated. Each still's EXIF orientation is
applied (its size is the size after it), so all stills must have one size after orientation.
"""

from __future__ import annotations

import io
import os
import re
import struct
from dataclasses import dataclass
from pathlib import Path
from zoneinfo import ZoneInfo

import numpy as np
import pandas as pd
from PIL import Image, ImageOps, UnidentifiedImageError

from shadowgt import settings as cfg
from shadowgt.errors import FootageError
from shadowgt.footage import archive
from shadowgt.footage.info import (
    FootageInfo,
    FootageKind,
    StillsIndex,
    TimeSource,
    check_frame_size,
    is_variable,
    warning,
)
from shadowgt.footage.times import exif_instant

STILL_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff")
_FORMATS = {"JPEG": "JPEG", "MPO": "JPEG", "PNG": "PNG", "TIFF": "TIFF"}
"""Pillow's format names read as stills (MPO: a camera's multi-picture JPEG)."""
_JUNK = re.compile(r"^(?:\..*|Thumbs\.db|desktop\.ini)$", re.IGNORECASE)
_EXIF_IFD, _ORIENTATION = 0x8769, 0x0112
_DATETIME_ORIGINAL, _SUBSEC_ORIGINAL, _OFFSET_ORIGINAL = 36867, 37521, 36881
_TRANSPOSED = {5, 6, 7, 8}
"""EXIF orientations that turn the picture a quarter: width and height swap."""


@dataclass(frozen=True)
class _Still:
    name: str
    width_px: int
    height_px: int
    date_time: str | None
    subsec: str | None
    offset: str | None


def natural_key(name: str) -> list:
    """Sort key putting ``img_2.jpg`` before ``img_10.jpg``."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


class StillsSource:
    """The stills of a zip or a folder, read one at a time within bounds (``read(name)`` → bytes)."""

    def __init__(self, path: Path):
        self.path = path
        self.container = "folder" if path.is_dir() else "zip"
        if self.container == "zip":
            self._zip = archive.open_zip(path)
            self._infos = {i.filename: i for i in archive.zip_members(self._zip, path.stat().st_size)}
            self.names = list(self._infos)
        else:
            self._zip = None
            self.names = _folder_names(path)

    def read(self, name: str) -> bytes:
        if self._zip is not None:
            return archive.read_member(self._zip, self._infos[name])
        try:
            return (self.path / name).read_bytes()
        except OSError as e:
            raise FootageError("file", f"{name} cannot be read ({e.strerror})") from None

    def close(self) -> None:
        if self._zip is not None:
            self._zip.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _folder_names(path: Path) -> list[str]:
    """A folder's files (not its subfolders), junk skipped, within the stills' count and size limits."""
    names, total = [], 0
    with os.scandir(path) as it:
        for entry in it:
            if not entry.is_file() or _JUNK.match(entry.name):
                continue
            size = entry.stat().st_size
            if size > cfg.FOOTAGE_MAX_STILL_BYTES:
                raise FootageError("file", f"{entry.name} is {size} bytes; a still may have at most "
                                           f"{cfg.FOOTAGE_MAX_STILL_BYTES}")
            total += size
            names.append(entry.name)
            if len(names) > cfg.FOOTAGE_MAX_STILLS or total > cfg.FOOTAGE_MAX_STILLS_BYTES:
                raise FootageError("file", f"the folder holds more than {cfg.FOOTAGE_MAX_STILLS} stills or "
                                           f"{cfg.FOOTAGE_MAX_STILLS_BYTES} bytes")
    return names


def _truncated(fmt: str, im: Image.Image, data: bytes) -> bool:
    if fmt == "JPEG":
        return not data.rstrip(b"\0").endswith(b"\xff\xd9")
    if fmt == "PNG":
        return b"IEND\xaeB`\x82" not in data[-4096:]
    tags = im.tag_v2  # TIFF: each strip (or tile) must lie inside the file
    for offsets_tag, counts_tag in ((273, 279), (324, 325)):
        offsets, counts = tags.get(offsets_tag), tags.get(counts_tag)
        if offsets and counts:
            offsets = offsets if isinstance(offsets, tuple) else (offsets,)
            counts = counts if isinstance(counts, tuple) else (counts,)
            if max(o + c for o, c in zip(offsets, counts)) > len(data):
                return True
    return False


def inspect_still(name: str, data: bytes) -> _Still:
    """One still's format, size after orientation and EXIF time tags, from its header (no pixels decoded).

    Raises
    ------
    FootageError
        Naming ``file`` and the still: not a JPEG, PNG or TIFF; truncated; over the camera limit.
    """
    if not name.lower().endswith(STILL_SUFFIXES):
        raise FootageError("file", f"{name} is not a still (.jpg, .jpeg, .png, .tif, .tiff): remove it")
    try:
        im = Image.open(io.BytesIO(data))
        fmt = _FORMATS.get(im.format)
        if fmt is None:
            raise FootageError("file", f"{name} is a {im.format} image; stills must be JPEG, PNG or TIFF")
        width, height = im.size
        exif = im.getexif()
        sub = exif.get_ifd(_EXIF_IFD)
        orientation = exif.get(_ORIENTATION, 1)
        truncated = _truncated(fmt, im, data)
    except FootageError:
        raise
    except (UnidentifiedImageError, Image.DecompressionBombError, OSError, ValueError, SyntaxError, KeyError,
            TypeError, IndexError, struct.error) as e:
        if "truncated" in str(e).lower():
            raise FootageError("file", f"{name} is truncated ({str(e)[:80]}): copy it again, whole") from None
        raise FootageError("file", f"{name} is not a readable JPEG, PNG or TIFF ({type(e).__name__}: "
                                   f"{str(e)[:120]})") from None
    if truncated:
        raise FootageError("file", f"{name} is truncated (its {fmt} data ends early): copy it again, whole")
    if orientation in _TRANSPOSED:
        width, height = height, width
    check_frame_size(width, height, name)

    def tag(k):
        v = sub.get(k)
        return v.decode("ascii", "replace") if isinstance(v, bytes) else (str(v).strip("\0 ") if v else None)

    return _Still(name, width, height, tag(_DATETIME_ORIGINAL), tag(_SUBSEC_ORIGINAL), tag(_OFFSET_ORIGINAL))


def probe_stills(path: Path, *, start_ns: int | None, interval_s: float | None, zone: ZoneInfo | None,
                 options: dict) -> FootageInfo:
    """:func:`shadowgt.footage.probe` for a zip or folder of stills (the options are checked already)."""
    with StillsSource(path) as src:
        stills = [inspect_still(n, src.read(n)) for n in sorted(src.names, key=natural_key)]
        container = src.container
    if not stills:
        raise FootageError("file", f"the {container} holds no stills (.jpg, .jpeg, .png, .tif, .tiff)")
    first = stills[0]
    for s in stills[1:]:
        if (s.width_px, s.height_px) != (first.width_px, first.height_px):
            raise FootageError("file", f"{s.name} is {s.width_px}×{s.height_px} px but {first.name} is "
                                       f"{first.width_px}×{first.height_px}: every still must have one size")
    warnings: list[dict] = []
    if interval_s is not None:
        if start_ns is None:
            raise FootageError("start", "interval_s times the stills from start: give start too")
        ns = start_ns + np.rint(np.arange(len(stills)) * interval_s * 1e9).astype(np.int64)
        source, tick = TimeSource.given, 1e-3
    else:
        stills, ns, zoned = _exif_times(stills, zone)
        if zoned:
            warnings.append(warning("timezone", f"{zoned} still(s)' EXIF times have no OffsetTimeOriginal: read as "
                                                f"local time in {zone.key}"))
        source = TimeSource.exif
        tick = 1e-3 if any(s.subsec for s in stills) else 1.0
        if start_ns is not None:
            ns, source = ns - ns[0] + start_ns, TimeSource.given
    same = np.flatnonzero(np.diff(ns) == 0)
    if same.size:
        warnings.append(warning("file", f"{same.size} still(s) share their time with the one before "
                                        f"(first: {stills[same[0] + 1].name} and {stills[same[0]].name})"))
    pts_s = (ns - ns[0]) / 1e9
    return FootageInfo(
        kind=FootageKind.stills, frames=len(stills), width_px=first.width_px, height_px=first.height_px,
        start_utc=pd.Timestamp(int(ns[0]), unit="ns", tz="UTC"), end_utc=pd.Timestamp(int(ns[-1]), unit="ns", tz="UTC"),
        time_source=source, fps=None, variable_frame_rate=is_variable(np.diff(pts_s), tick), rotation_deg=0,
        warnings=tuple(warnings), pts_s=pts_s, time_utc_ns=ns, speedup=1.0, options=options,
        index=StillsIndex(container=container, names=tuple(s.name for s in stills)))


def _exif_times(stills: list[_Still], zone: ZoneInfo | None) -> tuple[list[_Still], np.ndarray, int]:
    """Stills sorted by EXIF time (then name), their instants (ns UTC) and how many needed ``zone``."""
    timed, missing = [], []
    for s in stills:
        t = exif_instant(s.date_time, s.subsec, s.offset, zone, s.name)
        (missing if t is None else timed).append((s, t))
    if missing and not timed:
        raise FootageError("interval_s", "the stills carry no EXIF DateTimeOriginal: give start and interval_s "
                                         "(seconds between stills, in file-name order)")
    if missing:
        raise FootageError("file", f"{missing[0][0].name} has no EXIF DateTimeOriginal but {len(timed)} other "
                                   "still(s) do: remove it, or give start and interval_s to time the stills by name")
    order = sorted(range(len(timed)), key=lambda i: (timed[i][1][0], natural_key(timed[i][0].name)))
    ns = np.array([timed[i][1][0] for i in order], dtype=np.int64)
    return [timed[i][0] for i in order], ns, sum(t[1] for _, t in timed)


def decode_still(data: bytes, name: str) -> np.ndarray:
    """A still's pixels, EXIF orientation applied: (height, width, 3) uint8 RGB.

    16-bit grey stills keep their top 8 bits; transparency is dropped.

    Raises
    ------
    FootageError
        Naming ``file`` and the still when its data cannot be decoded.
    """
    try:
        im = ImageOps.exif_transpose(Image.open(io.BytesIO(data)))
        if im.mode in ("I;16", "I;16B", "I;16L", "I"):
            a = (np.asarray(im, dtype=np.uint32) >> 8).clip(0, 255).astype(np.uint8)
            return np.ascontiguousarray(np.repeat(a[:, :, None], 3, axis=2))
        return np.asarray(im.convert("RGB"))
    except (OSError, ValueError, SyntaxError, Image.DecompressionBombError) as e:
        raise FootageError("file", f"{name} cannot be decoded ({type(e).__name__}: {str(e)[:120]})") from None
