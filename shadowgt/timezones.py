"""The time zone at a place (timezonefinder, offline), and the warning when a request's zone disagrees.

A request's naive times are read in ``location.timezone``: coordinates in
Leuven with the zone left at America/Mexico_City are a valid request whose
"15:00" is 22:00 in Leuven, which silently renders the wrong sun. The check
compares UTC offsets, not names, at the request's start: Europe/Paris for a
point in Brussels is fine (same offset), UTC in winter London is fine,
Europe/London in summer is not. Over the sea timezonefinder answers the
nautical zones (``Etc/GMT+2``, one every 15° of longitude); a zone it cannot
name (none, or unknown to this Python's tz database) gives no warning.
"""

from __future__ import annotations

import threading
from datetime import datetime, timezone
from functools import lru_cache
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

_lock = threading.Lock()


@lru_cache(maxsize=1)
def _finder():
    from timezonefinder import TimezoneFinder

    return TimezoneFinder()


def zone_at(latitude_deg: float, longitude_deg: float) -> str | None:
    """The IANA time zone at a point, or None where timezonefinder names none.

    Parameters
    ----------
    latitude_deg : float
        Degrees north, in [-90, 90].
    longitude_deg : float
        Degrees east, in [-180, 180].
    """
    with _lock:  # TimezoneFinder reads its data files through shared handles
        name = _finder().timezone_at(lng=float(longitude_deg), lat=float(latitude_deg))
    return name or None


def _offset_text(offset) -> str:
    total = int(offset.total_seconds())
    sign = "+" if total >= 0 else "−"
    h, m = divmod(abs(total) // 60, 60)
    return f"UTC{sign}{h:02d}:{m:02d}"


def timezone_warnings(location, start: datetime) -> list[dict]:
    """Warnings (``[{"loc", "msg", "suggested"}]``) when ``location.timezone`` is not the zone at its coordinates.

    Parameters
    ----------
    location : shadowgt.request.Location
        The request's place (latitude, longitude, timezone).
    start : datetime
        The request's start; naive means local time in ``location.timezone``.

    Returns
    -------
    list of dict
        Empty when the given zone's UTC offset at ``start`` equals that of the
        zone at the coordinates (or when no zone is known there).
    """
    found = zone_at(location.latitude_deg, location.longitude_deg)
    if not found or found == location.timezone:
        return []
    try:
        there = ZoneInfo(found)
    except (ZoneInfoNotFoundError, ValueError):
        return []
    given = ZoneInfo(location.timezone)
    when = start if start.tzinfo is not None else start.replace(tzinfo=given)
    instant = when.astimezone(timezone.utc)
    off_given, off_there = instant.astimezone(given).utcoffset(), instant.astimezone(there).utcoffset()
    if off_given == off_there:
        return []
    return [{
        "loc": ["location", "timezone"],
        "msg": (f"{location.timezone} is {_offset_text(off_given)} at the start ({instant:%Y-%m-%d %H:%M} UTC) but "
                f"({location.latitude_deg:g}, {location.longitude_deg:g}) lies in {found} ({_offset_text(off_there)}): "
                f"times without an offset are read in {location.timezone}, so every local time is "
                f"{abs((off_there - off_given).total_seconds()) / 3600:g} h off there. Use {found} if the times are "
                f"local to the scene"),
        "suggested": found,
    }]


def request_warnings(request, first_utc=None) -> list[dict]:
    """Every warning of a :class:`~shadowgt.request.JobRequest`: its time zone, and its time (instants out
    of order or given twice). The zone is checked at ``first_utc`` (the first planned instant), else
    at the time's first instant as given (none for footage without ``start``)."""
    from shadowgt.request.time import first_instant, time_warnings

    first = first_utc if first_utc is not None else first_instant(request.location, request.time)
    out = [] if first is None else timezone_warnings(request.location, first)
    return out + time_warnings(request.location, request.time)
