"""The footage's clock: the probe's time options, EXIF and container times, local times across DST.

Instants are integers, nanoseconds since 1970-01-01 UTC, so a frame's time is exact to the
nanosecond whatever the footage's length. A local time (EXIF without ``OffsetTimeOriginal``, a
``start`` without an offset) is read in the given IANA zone; one that happens twice there (the night
the clocks go back) or never (the hour they skip) is refused by name, never guessed.
"""

from __future__ import annotations

import math
import re
from datetime import datetime, timedelta, timezone as dt_timezone
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

import pandas as pd

from shadowgt import settings as cfg
from shadowgt.errors import FootageError

_EPOCH = datetime(1970, 1, 1, tzinfo=dt_timezone.utc)
_EXIF_DATETIME = re.compile(r"\s*(\d{4})[:\-](\d{2})[:\-](\d{2})[ T](\d{2}):(\d{2}):(\d{2})")
_EXIF_OFFSET = re.compile(r"\s*(?:([+\-])(\d{2}):?(\d{2})|Z)\s*")
_SUBSEC = re.compile(r"\s*(\d{1,9})")
_FRACTION = re.compile(r"[T ]\d{2}:\d{2}:\d{2}[.,](\d{7,})")


def check_timezone(timezone: str | None) -> ZoneInfo | None:
    """The IANA zone named ``timezone`` (None stays None); FootageError naming ``timezone`` otherwise."""
    if timezone is None:
        return None
    if not isinstance(timezone, str) or not timezone.strip():
        raise FootageError("timezone", "give an IANA time zone name, e.g. Europe/Paris")
    try:
        return ZoneInfo(timezone.strip())
    except (ZoneInfoNotFoundError, ValueError):
        raise FootageError("timezone", f"{timezone[:80]!r} is not an IANA time zone: give one such as "
                                       "Europe/Paris or America/Mexico_City") from None


def check_speedup(speedup) -> float:
    """``speedup`` as a float in (0, FOOTAGE_MAX_SPEEDUP]; FootageError naming ``speedup`` otherwise."""
    try:
        value = float(speedup)
    except (TypeError, ValueError):
        raise FootageError("speedup", f"{str(speedup)[:80]!r} is not a number: give the real seconds a "
                                      "second of video spans (1 for real time, 60 for a minute a second)") from None
    if not math.isfinite(value) or not 0 < value <= cfg.FOOTAGE_MAX_SPEEDUP:
        raise FootageError("speedup", f"must be a number in (0, {cfg.FOOTAGE_MAX_SPEEDUP:g}]: real seconds a second "
                                      f"of video (1 for real time); got {speedup}")
    return value


def check_interval(interval_s) -> float | None:
    """``interval_s`` as a float ≥ MIN_TIME_STEP_S (None stays None); FootageError naming it otherwise."""
    if interval_s is None:
        return None
    try:
        value = float(interval_s)
    except (TypeError, ValueError):
        raise FootageError("interval_s", f"{str(interval_s)[:80]!r} is not a number of seconds") from None
    if not math.isfinite(value) or value < cfg.MIN_TIME_STEP_S or value > 366 * 86400:
        raise FootageError("interval_s", f"must be seconds between stills, from {cfg.MIN_TIME_STEP_S:g} to a year; "
                                         f"got {interval_s}")
    return value


def localize(naive: datetime, zone: ZoneInfo, what: str, field: str) -> datetime:
    """The instant a wall-clock ``naive`` time names in ``zone``; refused when it names two or none.

    Parameters
    ----------
    naive : datetime
        A wall-clock time, no tzinfo.
    zone : ZoneInfo
    what : str
        How the message names the time (``"IMG_0042.jpg: 2021-10-31 02:30:00"``).
    field : str
        The field the error names.

    Raises
    ------
    FootageError
        The time happens twice in ``zone`` (clocks went back) or never (clocks skipped it).
    """
    early, late = naive.replace(tzinfo=zone, fold=0), naive.replace(tzinfo=zone, fold=1)
    if early.utcoffset() == late.utcoffset():
        return early
    round_trip = early.astimezone(dt_timezone.utc).astimezone(zone).replace(tzinfo=None)
    if round_trip != naive:
        raise FootageError(field, f"{what} never happens in {zone.key} (the clocks skip it: "
                                  f"{_offset(early)} then {_offset(late)}): the camera's clock or the time zone is "
                                  "wrong; give times with an offset, or start and interval_s")
    raise FootageError(field, f"{what} happens twice in {zone.key} (the clocks go back: {_offset(early)}, then "
                              f"{_offset(late)}) and carries no UTC offset to tell which: give times with an "
                              "offset (EXIF OffsetTimeOriginal), or start and interval_s")


def _offset(t: datetime) -> str:
    total = int(t.utcoffset().total_seconds())
    h, m = divmod(abs(total) // 60, 60)
    return f"UTC{'+' if total >= 0 else '-'}{h:02d}:{m:02d}"


def to_ns(t: datetime) -> int:
    """Nanoseconds since 1970-01-01 UTC of an aware datetime (exact: integer arithmetic)."""
    d = t - _EPOCH
    return (d.days * 86400 + d.seconds) * 1_000_000_000 + d.microseconds * 1000


def check_year(ns: int, what: str, field: str) -> int:
    """``ns`` unchanged when its year lies in MIN_TIME_YEAR..MAX_TIME_YEAR (pandas' nanosecond range)."""
    if not _MIN_NS <= ns < _MAX_NS:
        raise FootageError(field, f"{what} lies outside the years {cfg.MIN_TIME_YEAR}–{cfg.MAX_TIME_YEAR}")
    return ns


_MIN_NS = to_ns(datetime(cfg.MIN_TIME_YEAR, 1, 1, tzinfo=dt_timezone.utc))
_MAX_NS = to_ns(datetime(cfg.MAX_TIME_YEAR + 1, 1, 1, tzinfo=dt_timezone.utc))


def parse_start(start, zone: ZoneInfo | None) -> int | None:
    """``start`` (ISO 8601 text, datetime or pandas.Timestamp) → ns UTC; None stays None.

    A time with an offset is taken as it is; one without is read in ``zone`` (refused when ``zone``
    is None, or when it is ambiguous or nonexistent there).

    Raises
    ------
    FootageError
        Naming ``start``.
    """
    if start is None:
        return None
    if isinstance(start, str):
        text = start.strip()
        try:
            t = datetime.fromisoformat(text[:-1] + "+00:00" if text.endswith(("Z", "z")) else text)
        except ValueError:
            raise FootageError("start", f"{start[:80]!r} is not an ISO 8601 time: give e.g. "
                                        "2012-06-23T15:00:03.250-05:00") from None
        digits = _FRACTION.search(text)  # fromisoformat keeps microseconds: the 7th to 9th digits are ours
        nanos = int(digits.group(1)[6:9].ljust(3, "0")) if digits else 0
    elif isinstance(start, pd.Timestamp):
        t, nanos = start.to_pydatetime(warn=False), start.nanosecond
    elif isinstance(start, datetime):
        t, nanos = start, 0
    else:
        raise FootageError("start", f"give an ISO 8601 time with an offset, not {type(start).__name__}")
    if t.tzinfo is None or t.utcoffset() is None:
        if zone is None:
            raise FootageError("start", f"{t.isoformat()} has no UTC offset: give one (e.g. "
                                        f"{t.isoformat()}+02:00) or a timezone")
        t = localize(t, zone, f"start {t.isoformat()}", "start")
    return check_year(to_ns(t) + nanos, f"start {t.isoformat()}", "start")


def exif_instant(date_time: str | None, subsec: str | None, offset: str | None, zone: ZoneInfo | None,
                 name: str) -> tuple[int, bool] | None:
    """One still's instant from its EXIF tags → (ns UTC, whether ``zone`` was needed); None without a time.

    Parameters
    ----------
    date_time : str or None
        ``DateTimeOriginal``, ``"YYYY:MM:DD HH:MM:SS"`` wall-clock time.
    subsec : str or None
        ``SubSecTimeOriginal``: decimal digits of the second's fraction (``"25"`` is 0.25 s).
    offset : str or None
        ``OffsetTimeOriginal``, ``"+02:00"``: the wall clock's UTC offset.
    zone : ZoneInfo or None
        Read the wall-clock time here when there is no offset.
    name : str
        The still, for messages.

    Raises
    ------
    FootageError
        Naming ``timezone`` when there is neither offset nor zone; naming ``file`` when the time is
        impossible, or ambiguous or nonexistent in ``zone``.
    """
    m = _EXIF_DATETIME.match(date_time or "")
    if m is None:
        return None
    try:
        wall = datetime(*map(int, m.groups()))
    except ValueError:
        raise FootageError("file", f"{name}: DateTimeOriginal {date_time.strip()[:40]!r} is not a date and "
                                   "time") from None
    digits = _SUBSEC.match(subsec or "")
    frac_ns = int(digits.group(1).ljust(9, "0")) if digits else 0
    off = _EXIF_OFFSET.fullmatch(offset or "")
    what = f"{name}: {wall.isoformat(sep=' ')}"
    if off is not None:
        sign, hh, mm = off.groups()
        delta = timedelta(hours=int(hh), minutes=int(mm)) * (-1 if sign == "-" else 1) if sign else timedelta(0)
        if abs(delta) > timedelta(hours=18):
            raise FootageError("file", f"{name}: OffsetTimeOriginal {offset!r} is not a UTC offset")
        t, zoned = wall.replace(tzinfo=dt_timezone(delta)), False
    elif zone is None:
        raise FootageError("timezone", f"{name}'s EXIF time {wall.isoformat(sep=' ')} has no OffsetTimeOriginal: "
                                       "give the timezone the camera's clock kept (the API uses location.timezone)")
    else:
        t, zoned = localize(wall, zone, what, "file"), True
    return check_year(to_ns(t) + frac_ns, what, "file"), zoned


def container_instant(text: str, zone: ZoneInfo | None) -> tuple[int, bool] | None:
    """A container's ``creation_time`` text → (ns UTC, whether ``zone`` was needed); None when unset.

    FFmpeg writes ``2012-06-23T20:00:03.000000Z``; QuickTime's ``creationdate`` has an offset
    (``2012-06-23T15:00:03-0500``); an AVI's ``IDIT`` date comes without one (read in ``zone``).
    A time before 1980 is a camera that never had its clock set (MP4's zero is 1904): unset.

    Raises
    ------
    FootageError
        Naming ``timezone`` for a time without an offset when ``zone`` is None; naming ``start``
        for text that is no time.
    """
    s = text.strip()
    s = re.sub(r"([+\-]\d{2})(\d{2})$", r"\1:\2", s[:-1] + "+00:00" if s.endswith(("Z", "z")) else s)
    try:
        t = datetime.fromisoformat(s)
    except ValueError:
        raise FootageError("start", f"the video's creation time {text[:60]!r} is not a time: give start") from None
    if t.year < 1980:
        return None
    if t.tzinfo is None:
        if zone is None:
            raise FootageError("timezone", f"the video's creation time {t.isoformat()} has no UTC offset: give the "
                                           "timezone its camera's clock kept, or start")
        return check_year(to_ns(localize(t, zone, f"creation time {t.isoformat()}", "start")),
                          "the creation time", "start"), True
    return check_year(to_ns(t), f"the video's creation time {t.isoformat()}", "start"), False
