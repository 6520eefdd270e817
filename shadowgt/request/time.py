"""When the frames are: ``time`` (a range stepped in UTC), local wall times, and the checks at a place.

The request's ``time`` is a :class:`TimeRange`; other ways of giving the
instants (a list, the footage's own clock) belong here beside it, as the
members of one ``time`` union.
"""

from __future__ import annotations

import math
import re
from datetime import datetime, time as dtime, timezone
from typing import Annotated
from zoneinfo import ZoneInfo

from pydantic import AfterValidator, BeforeValidator, Field, field_validator

from shadowgt import settings as limits
from shadowgt.request.base import Flag, Number, _field_error, _Strict
from shadowgt.request.location import Location, NorthReference


# ASCII digits only: Python's \d also matches Arabic-Indic and other Unicode digits, which int() reads.
_CLOCK = re.compile(r"([01][0-9]|2[0-3]):([0-5][0-9])(?::([0-5][0-9]))?")


def _parse_clock(v: str) -> dtime:
    m = _CLOCK.fullmatch(v) if isinstance(v, str) else None
    if m is None and isinstance(v, str) and re.fullmatch(r"[0-9:.]+(Z|[+-][0-9:]+)", v):
        raise ValueError("daily_window times are local times and take no offset")
    if m is None:
        raise ValueError(f"must be a local time of day HH:MM or HH:MM:SS, got {str(v)[:32]!r}")
    return dtime(int(m.group(1)), int(m.group(2)), int(m.group(3) or 0))


def localize(dt: datetime, zone: ZoneInfo) -> datetime:
    """An aware datetime for ``dt``: naive values are local wall time in ``zone``.

    Parameters
    ----------
    dt : datetime.datetime
        Aware (returned as it is) or naive (a wall-clock time in ``zone``).
    zone : zoneinfo.ZoneInfo
        The place's time zone (:attr:`Location.zone`).

    Returns
    -------
    datetime.datetime
        Aware.

    Raises
    ------
    ValueError
        For wall times that a DST change skips or repeats, since either guess
        would silently shift the sun by an hour.
    """
    if dt.tzinfo is not None:
        return dt
    a = dt.replace(tzinfo=zone, fold=0)
    b = dt.replace(tzinfo=zone, fold=1)
    if a.utcoffset() != b.utcoffset():
        # Either ambiguous (repeated) or non-existent (skipped) wall time.
        back = a.astimezone(timezone.utc).astimezone(zone).replace(tzinfo=None)
        if back != dt:
            raise ValueError(f"{dt.isoformat()} does not exist in {zone.key} (skipped by a DST change); give a UTC offset")
        raise ValueError(f"{dt.isoformat()} happens twice in {zone.key} (DST change); give a UTC offset to say which")
    return a


def _not_a_number(v):
    if isinstance(v, (int, float)):
        raise ValueError("must be an ISO 8601 date and time string, not a number")
    return v


def _plannable_year(v: datetime) -> datetime:
    # Frames are planned on pandas' nanosecond timestamps (1677-09-21 to 2262-04-11); years
    # 0001 or 9999 would also overflow datetime itself when moved to UTC.
    if not limits.MIN_TIME_YEAR <= v.year <= limits.MAX_TIME_YEAR:
        raise ValueError(f"the year must be from {limits.MIN_TIME_YEAR} to {limits.MAX_TIME_YEAR} "
                         f"(frames are planned in nanoseconds), got {v.year}")
    return v


IsoDatetime = Annotated[datetime, BeforeValidator(_not_a_number), AfterValidator(_plannable_year)]
"""An ISO 8601 string only: a bare number is not taken for seconds since 1970; a year that can be planned."""


class TimeRange(_Strict):
    """Frames are stepped in UTC from ``start`` to ``end`` inclusive.

    Attributes
    ----------
    start, end : str
        ISO 8601 date and time, e.g. ``"2012-06-23T15:00:00"``. Without a UTC
        offset it is local wall time in ``location.timezone``; a wall time that a
        DST change skips or repeats must then carry an offset. ``end`` must not
        be before ``start``. Years 1678 to 2261 (frames are planned in
        nanoseconds); a bare number is refused, not read as seconds since 1970.
    step_s : float
        Seconds between frames, at least 0.001 and at most 366 days. Steps are
        counted in UTC, so a DST change neither drops nor repeats a frame; the
        last frame is the last step at or before ``end``, and the range may make
        at most 2,000,000 steps (and a job at most 1,000,000 frames).
    daily_window : list of str, optional
        ``["HH:MM", "HH:MM"]`` (or ``HH:MM:SS``): keep only frames whose local
        wall-clock time of day is in it, start inclusive, end exclusive. A
        window whose end is before its start wraps past midnight
        (``["20:00", "04:00"]``). Local times: no UTC offset.
    skip_night : bool, default false
        Drop frames whose sun is at or below the horizon (apparent elevation).
        Kept night frames get an all-zero mask.
    """

    start: IsoDatetime = Field(description="ISO 8601; without an offset, local time in location.timezone")
    end: IsoDatetime = Field(description="ISO 8601; without an offset, local time in location.timezone")
    step_s: Number = Field(ge=limits.MIN_TIME_STEP_S, le=366 * 86400.0,
                           description=f"seconds between frames (at least {limits.MIN_TIME_STEP_S:g})")
    daily_window: list[str] | None = Field(
        default=None,
        min_length=2,
        max_length=2,
        description='local times of day ["HH:MM", "HH:MM"]: start inclusive, end exclusive; may wrap past midnight',
    )
    skip_night: Flag = Field(default=False, description="drop frames whose sun is at or below the horizon")

    @field_validator("daily_window")
    @classmethod
    def _window(cls, v: list[str] | None) -> list[str] | None:
        if v is None:
            return v
        a, b = (_parse_clock(x) for x in v)
        if a == b:
            raise ValueError("daily_window start and end must differ")
        return v

    def window_clock(self) -> tuple[dtime, dtime] | None:
        """``daily_window`` as two :class:`datetime.time` (local), or None."""
        if self.daily_window is None:
            return None
        return _parse_clock(self.daily_window[0]), _parse_clock(self.daily_window[1])


def check_time_range(location: Location, time_range: TimeRange) -> tuple[datetime, datetime]:
    """Cross-checks of a time range at a place; the aware (start, end).

    Parameters
    ----------
    location : Location
    time_range : TimeRange

    Returns
    -------
    start, end : datetime.datetime
        Aware; naive times are local in ``location.timezone`` (:func:`localize`).

    Raises
    ------
    RequestFieldError
        Naming ``time.start``, ``time.end`` or ``time.step_s``: a wall time a DST
        change skips or repeats, an end before the start, more than
        ``MAX_TIME_STEPS`` steps, or (magnetic north) a date outside the World
        Magnetic Model's years.
    """
    zone = location.zone
    try:
        start = localize(time_range.start, zone)
    except ValueError as e:
        raise _field_error(("time", "start"), str(e)) from None
    try:
        end = localize(time_range.end, zone)
    except ValueError as e:
        raise _field_error(("time", "end"), str(e)) from None
    if end < start:
        raise _field_error(("time", "end"), "must not be before time.start")
    # A float quotient: a step of 5e-324 s makes it infinite, which math.floor cannot take.
    ratio = (end - start).total_seconds() / time_range.step_s
    if not ratio < limits.MAX_TIME_STEPS:
        steps = "more than " + str(limits.MAX_TIME_STEPS) if not math.isfinite(ratio) else str(math.floor(ratio) + 1)
        raise _field_error(
            ("time", "step_s"), f"start to end makes {steps} steps; at most {limits.MAX_TIME_STEPS} are allowed"
        )
    steps = math.floor(ratio) + 1
    if steps > limits.MAX_TIME_STEPS:
        raise _field_error(
            ("time", "step_s"), f"start to end makes {steps} steps; at most {limits.MAX_TIME_STEPS} are allowed"
        )
    if location.north_reference is NorthReference.magnetic:
        from shadowgt.sun import magnetic_model_years

        lo, hi = magnetic_model_years()
        for name, t in (("start", start), ("end", end)):
            y = t.year + (t.timetuple().tm_yday - 1) / 365.25
            if not lo <= y < hi:
                raise _field_error(
                    ("time", name),
                    f"north_reference magnetic needs a date the World Magnetic Model covers ({lo:.0f}–{hi:.0f})",
                )
    return start, end
