"""When the frames are: the three forms of ``time``, local wall times, and the checks at a place.

The request's ``time`` is one of three forms, chosen by its keys (:data:`TimeForm`):

* :class:`TimeRange` (``start``, ``end``, ``step_s``): frames stepped in UTC;
* :class:`TimeInstants` (``instants``): any list of instants, irregular, with gaps;
* :class:`TimeFootage` (``footage``): the frames of a video or of stills at the
  footage's own clock: all of them, or one every ``every_s`` seconds or every
  ``every_frames`` frames.

Every form takes ``clock_offset_s``, added to each of its instants: the sun is
computed at camera-clock time + ``clock_offset_s``, which corrects a camera
clock that runs early or late (a fit solves for it). The job's instants (its
frame table's ``time_utc``) are the corrected ones. Every form takes
``daily_window`` and ``skip_night`` too, applied to the corrected instants.
"""

from __future__ import annotations

import math
import re
from datetime import datetime, time as dtime, timedelta, timezone
from typing import Annotated, Any, Union
from zoneinfo import ZoneInfo

from pydantic import AfterValidator, BeforeValidator, Field, ValidationInfo, WrapValidator, field_validator, model_validator

from shadowgt import settings as limits
from shadowgt.request.base import Count, Flag, Number, RequestFieldError, _field_error, _Strict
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

ClockOffset = Annotated[Number, Field(
    ge=-limits.MAX_CLOCK_OFFSET_S, le=limits.MAX_CLOCK_OFFSET_S,
    description="seconds added to each instant of this time form (camera clock + clock_offset_s = true time)")]
"""``clock_offset_s``: seconds added to every instant of a time form, at most a century either way."""
DailyWindow = Annotated[list[str] | None, Field(
    min_length=2, max_length=2,
    description='local times of day ["HH:MM", "HH:MM"]: start inclusive, end exclusive; may wrap past midnight')]
SkipNight = Annotated[Flag, Field(description="drop frames whose sun is at or below the horizon")]


class _TimeForm(_Strict):
    """What the three forms of ``time`` share: ``clock_offset_s``, ``daily_window``, ``skip_night``.

    Each form declares those fields itself, after its own, so that a form's
    schema lists its own fields first.
    """

    @field_validator("daily_window", check_fields=False)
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

    @property
    def offset_ns(self) -> int:
        """``clock_offset_s`` in integer nanoseconds (rounded to the nearest)."""
        return round(self.clock_offset_s * 1e9)


class TimeRange(_TimeForm):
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
    clock_offset_s : float, default 0
        Seconds added to every instant (``start``, ``end`` and each step read on
        the camera's clock; the sun is computed at clock time +
        ``clock_offset_s``). At most a century either way.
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
    clock_offset_s: ClockOffset = 0.0
    daily_window: DailyWindow = None
    skip_night: SkipNight = False


class TimeInstants(_TimeForm):
    """Frames at any list of instants: irregular, with gaps.

    Attributes
    ----------
    instants : list of str
        ISO 8601 dates and times, e.g. ``"2012-06-23T15:00:03.250-05:00"``, one
        a frame; without a UTC offset, local wall time in ``location.timezone``
        (a wall time that a DST change skips or repeats must then carry an
        offset). At least 1 and at most 100,000; years 1678 to 2261. They are
        sorted, and an instant given twice (the same UTC instant, however
        written) is kept once; a warning says so.
    clock_offset_s : float, default 0
        Seconds added to every instant (the instants read on the camera's
        clock). At most a century either way.
    daily_window : list of str, optional
        As in :class:`TimeRange`: keep only the instants whose local time of
        day is in it.
    skip_night : bool, default false
        Drop the instants whose sun is at or below the horizon.
    """

    instants: list[IsoDatetime] = Field(
        min_length=1, max_length=limits.MAX_TIME_INSTANTS,
        description="ISO 8601 instants, one a frame; without an offset, local time in location.timezone")
    clock_offset_s: ClockOffset = 0.0
    daily_window: DailyWindow = None
    skip_night: SkipNight = False


class TimeFootage(_TimeForm):
    """Frames at a footage's own clock: each frame's instant from its video container or its EXIF.

    Attributes
    ----------
    footage : str
        The footage: on the API, the ``id`` ``POST /v1/footage`` gave; in
        :func:`shadowgt.render` and ``shadowgt render``, a file path too (a
        video, a zip or a folder of stills, probed there). The job's camera must
        have the footage's size.
    every_s : float, optional
        Take one frame every ``every_s`` seconds of the footage's clock: the
        first frame at or after each multiple of ``every_s`` from the first
        frame taken (a gap in the footage takes the first frame after it). At
        least 0.001.
    every_frames : int, optional
        Take every ``every_frames``-th frame from the first taken. Give
        ``every_s`` or ``every_frames`` or neither (every frame).
    start, end : str, optional
        Take only the frames from ``start`` to ``end`` inclusive, instants on
        the footage's own clock (before ``clock_offset_s``), as
        ``GET /v1/footage/{id}/times`` lists them; without a UTC offset, local
        wall time in ``location.timezone``.
    clock_offset_s : float, default 0
        Seconds added to every frame's instant: the footage's clock + ``clock_offset_s``
        is the true time at which the sun is computed. At most a century either way.
    daily_window : list of str, optional
        As in :class:`TimeRange`, on the corrected local time.
    skip_night : bool, default false
        Drop the frames whose sun is at or below the horizon.
    """

    footage: str = Field(min_length=1, max_length=4096,
                         description="a footage id (POST /v1/footage); in the library and CLI also a file path")
    every_s: Number | None = Field(default=None, ge=limits.MIN_TIME_STEP_S, le=366 * 86400.0,
                                   description="one frame every every_s seconds of the footage's clock")
    every_frames: Count | None = Field(default=None, ge=1, le=limits.FOOTAGE_MAX_VIDEO_FRAMES,
                                       description="every every_frames-th frame")
    start: IsoDatetime | None = Field(default=None, description="the first instant to take (footage clock)")
    end: IsoDatetime | None = Field(default=None, description="the last instant to take (footage clock)")
    clock_offset_s: ClockOffset = 0.0
    daily_window: DailyWindow = None
    skip_night: SkipNight = False

    @model_validator(mode="after")
    def _one_sampling(self) -> "TimeFootage":
        if self.every_s is not None and self.every_frames is not None:
            raise _field_error(("every_frames",), "give every_s or every_frames, not both")
        return self


TIME_FORMS: dict[str, type[_TimeForm]] = {"instants": TimeInstants, "footage": TimeFootage}
"""The key that chooses a form of ``time``; without either, the form is a :class:`TimeRange`."""


def _form_of(value: dict) -> type[_TimeForm]:
    chosen = [key for key in TIME_FORMS if key in value]
    if len(chosen) > 1:
        raise _field_error((chosen[1],), f"give one form of time: {' or '.join(chosen)}, not both")
    model = TIME_FORMS[chosen[0]] if chosen else TimeRange
    for key in value:
        if key in model.model_fields:
            continue
        owners = [m for m in (TimeRange, *TIME_FORMS.values()) if m is not model and key in m.model_fields]
        if owners:
            what = {TimeRange: "a range (start, end, step_s)", TimeInstants: "a list of instants",
                    TimeFootage: "footage"}
            raise _field_error((key,), f"{key} belongs to a time given as {what[owners[0]]}; this time is given "
                                       f"as {what[model]}: it takes {', '.join(model.model_fields)}")
    return model


def _choose_form(value: Any, handler, info: ValidationInfo):
    # One model by the input's keys, validated on its own: an error names time.step_s, never
    # pydantic's union members (time.TimeRange.step_s beside time.TimeInstants.instants).
    if isinstance(value, _TimeForm):
        return value
    if isinstance(value, dict):
        return _form_of(value).model_validate(value, context=info.context)
    raise ValueError('must be an object: {"start", "end", "step_s"} (a range), {"instants": [...]} (a list) '
                     'or {"footage": id} (a footage\'s own clock)')


TimeForm = Annotated[Union[TimeRange, TimeInstants, TimeFootage], WrapValidator(_choose_form)]
"""``time``: a :class:`TimeRange`, :class:`TimeInstants` or :class:`TimeFootage`, chosen by its keys
(``instants`` → a list, ``footage`` → footage, else a range)."""


def _year_error(loc: tuple, t: datetime, what: str) -> RequestFieldError | None:
    if not limits.MIN_TIME_YEAR <= t.year <= limits.MAX_TIME_YEAR:
        return _field_error(loc, f"{what} falls in {t.year}; instants must lie from {limits.MIN_TIME_YEAR} to "
                                 f"{limits.MAX_TIME_YEAR} (frames are planned in nanoseconds)")
    return None


def _shifted(t: datetime, offset_s: float) -> datetime:
    try:
        return (t.astimezone(timezone.utc) + timedelta(seconds=offset_s))
    except OverflowError:
        return t.replace(year=1 if offset_s < 0 else 9999)


def _check_corrected(location: Location, time: _TimeForm, first: datetime, last: datetime,
                     locs: tuple[tuple, tuple]) -> None:
    """The corrected first and last instants (``locs`` name them below ``time``): plannable years,
    and the magnetic model's years."""
    for loc, t in zip(locs, (first, last)):
        name = ".".join(map(str, loc))
        corrected = _shifted(t, time.clock_offset_s)
        where = ("time", "clock_offset_s") if time.clock_offset_s else ("time", *loc)
        err = _year_error(where, corrected, f"{name} + clock_offset_s" if time.clock_offset_s else name)
        if err is not None:
            raise err
    if location.north_reference is NorthReference.magnetic:
        from shadowgt.sun import magnetic_model_years

        lo, hi = magnetic_model_years()
        for loc, t in zip(locs, (first, last)):
            t = _shifted(t, time.clock_offset_s)
            y = t.year + (t.timetuple().tm_yday - 1) / 365.25
            if not lo <= y < hi:
                raise _field_error(
                    ("time", *loc),
                    f"north_reference magnetic needs a date the World Magnetic Model covers ({lo:.0f}–{hi:.0f})",
                )


def check_time_range(location: Location, time_range: TimeRange) -> tuple[datetime, datetime]:
    """Cross-checks of a time range at a place; the aware (start, end), on the camera's clock.

    Parameters
    ----------
    location : Location
    time_range : TimeRange

    Returns
    -------
    start, end : datetime.datetime
        Aware; naive times are local in ``location.timezone`` (:func:`localize`).
        ``clock_offset_s`` is not added.

    Raises
    ------
    RequestFieldError
        Naming ``time.start``, ``time.end``, ``time.step_s`` or
        ``time.clock_offset_s``: a wall time a DST change skips or repeats, an
        end before the start, more than ``MAX_TIME_STEPS`` steps, an offset that
        moves the instants out of the years that can be planned, or (magnetic
        north) a date outside the World Magnetic Model's years.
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
    _check_corrected(location, time_range, start, end, (("start",), ("end",)))
    return start, end


def instants_utc_ns(location: Location, time: TimeInstants) -> "np.ndarray":
    """The instants of a :class:`TimeInstants` in UTC, sorted and each once, before ``clock_offset_s``.

    Parameters
    ----------
    location : Location
        Naive instants are local wall times in its ``timezone``.
    time : TimeInstants

    Returns
    -------
    numpy.ndarray
        int64 nanoseconds since 1970-01-01 UTC, ascending, unique.

    Raises
    ------
    RequestFieldError
        Naming ``time.instants.<k>``: a wall time a DST change skips or repeats.
    """
    return _instants(location, time)[0]


def _instants(location: Location, time: TimeInstants):
    import numpy as np
    import pandas as pd

    given = time.instants
    ns = np.empty(len(given), dtype=np.int64)
    naive = [k for k, t in enumerate(given) if t.tzinfo is None]
    aware = [k for k, t in enumerate(given) if t.tzinfo is not None]
    if aware:
        ns[aware] = pd.to_datetime([given[k] for k in aware], utc=True).as_unit("ns").asi8
    if naive:
        local = pd.DatetimeIndex([given[k] for k in naive]).as_unit("ns")
        placed = local.tz_localize(location.timezone, ambiguous="NaT", nonexistent="NaT")
        bad = np.flatnonzero(placed.isna())
        if bad.size:
            k = naive[int(bad[0])]
            try:
                localize(given[k], location.zone)
            except ValueError as e:
                raise _field_error(("time", "instants", k), str(e)) from None
        ns[naive] = placed.as_unit("ns").asi8
    order = np.argsort(ns, kind="stable")
    sorted_ns = ns[order]
    keep = np.ones(len(sorted_ns), dtype=bool)
    keep[1:] = sorted_ns[1:] != sorted_ns[:-1]
    unsorted = bool((ns[1:] < ns[:-1]).any()) if len(ns) > 1 else False
    return sorted_ns[keep], unsorted, int((~keep).sum()), order


def check_time_instants(location: Location, time: TimeInstants) -> None:
    """Cross-checks of a list of instants at a place (see :func:`instants_utc_ns`), and the corrected years."""
    ns, _, _, order = _instants(location, time)
    _check_corrected(location, time, _utc(ns[0]), _utc(ns[-1]),
                     (("instants", int(order[0])), ("instants", int(order[-1]))))


def _utc(ns) -> datetime:
    import pandas as pd

    return pd.Timestamp(int(ns), unit="ns", tz="UTC").to_pydatetime(warn=False)


def footage_bounds(location: Location, time: TimeFootage) -> tuple[datetime | None, datetime | None]:
    """``start`` and ``end`` of a :class:`TimeFootage` at a place (aware; None when not given).

    Raises
    ------
    RequestFieldError
        Naming ``time.start`` or ``time.end``: a wall time a DST change skips
        or repeats, an end before the start.
    """
    zone = location.zone
    out = []
    for name in ("start", "end"):
        t = getattr(time, name)
        try:
            out.append(None if t is None else localize(t, zone))
        except ValueError as e:
            raise _field_error(("time", name), str(e)) from None
    if out[0] is not None and out[1] is not None and out[1] < out[0]:
        raise _field_error(("time", "end"), "must not be before time.start")
    return out[0], out[1]


def check_time(location: Location, time: _TimeForm) -> None:
    """The cross-checks of any form of ``time`` at a place.

    A footage's own instants are checked when the job is planned
    (:func:`shadowgt.plan.select_instants`), where the footage is known.

    Raises
    ------
    RequestFieldError
        Naming the field under ``time``.
    """
    if isinstance(time, TimeRange):
        check_time_range(location, time)
    elif isinstance(time, TimeInstants):
        check_time_instants(location, time)
    else:
        footage_bounds(location, time)


def time_warnings(location: Location, time: _TimeForm) -> list[dict]:
    """Warnings about a ``time`` that is accepted: instants given out of order, or twice.

    Returns
    -------
    list of dict
        ``[{"loc": ["time", "instants"], "msg": ...}]``, or empty.
    """
    if not isinstance(time, TimeInstants):
        return []
    ns, unsorted, dropped, _ = _instants(location, time)
    said = []
    if unsorted:
        said.append("they were not in order and were sorted")
    if dropped:
        said.append(f"{dropped} instant{'s' if dropped > 1 else ''} given more than once "
                    f"{'were' if dropped > 1 else 'was'} kept once")
    if not said:
        return []
    return [{"loc": ["time", "instants"], "msg": f"{len(ns)} frames: " + "; ".join(said)}]


def first_instant(location: Location, time: _TimeForm) -> datetime | None:
    """The form's first instant as given (aware, before ``clock_offset_s``); None for footage without ``start``."""
    if isinstance(time, TimeRange):
        return localize(time.start, location.zone)
    if isinstance(time, TimeInstants):
        return _utc(instants_utc_ns(location, time)[0])
    return footage_bounds(location, time)[0]
