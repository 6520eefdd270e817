"""Frame planning: which instants a job renders, and the sun at each.

A range's frames are stepped in UTC from start to end inclusive, so a DST change
neither drops nor repeats a frame; a list's instants are sorted and kept once; a
footage's frames are taken at its own clock (all, or every ``every_s`` or
``every_frames``, between ``start`` and ``end``). Then ``clock_offset_s`` is
added to each instant, the daily window is applied in local wall time, and with
``skip_night`` frames whose sun is at or below the horizon are dropped. All of it
is vectorised: tens of thousands of frames plan in a fraction of a second.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pandas as pd

from shadowgt import settings as limits
from shadowgt.request import (JobRequest, Location, NorthReference, RequestFieldError, TimeFootage, TimeInstants,
                             TimeRange, check_time_range, footage_bounds, instants_utc_ns)
from shadowgt.sun import decimal_year, spa_sun_position, sun_direction_enu, wmm_declination_deg


@dataclass(frozen=True)
class FramePlan:
    """Every planned frame of a job; arrays have shape ``(N,)`` (``(N, 3)`` for vectors)."""

    times_utc: pd.DatetimeIndex
    times_local: pd.DatetimeIndex
    sun_azimuth_deg: np.ndarray
    """Clockwise from true north."""
    sun_elevation_deg: np.ndarray
    sun_apparent_elevation_deg: np.ndarray
    magnetic_declination_deg: np.ndarray
    """East-positive; zeros when the scene's north is true north."""
    sun_azimuth_scene_deg: np.ndarray
    """Clockwise from the scene's +y axis: the azimuth the renderer uses."""
    location: Location | None = None
    """The place (for the clear-sky irradiance); None for plans of chosen suns."""
    linke_turbidity: float | None = None
    """Linke turbidity of the clear sky; None: pvlib's monthly climatology at the place."""
    footage_frame: np.ndarray | None = None
    """A footage-timed plan: each frame's number in its footage (int64); None otherwise."""
    footage_time_ns: np.ndarray | None = None
    """And that footage frame's instant on the footage's own clock, int64 ns since 1970 UTC."""

    def __len__(self) -> int:
        return len(self.times_utc)

    @cached_property
    def irradiance(self) -> "pd.DataFrame | None":
        """Ineichen clear-sky DNI, DHI, GHI (W/m²) at each frame (:mod:`shadowgt.daylight`); None without a place."""
        if self.location is None:
            return None
        return self._irradiance_of(slice(0, len(self)))

    def _irradiance_of(self, sl: slice) -> "pd.DataFrame":
        from shadowgt.daylight import clear_sky_ineichen

        loc = self.location
        return clear_sky_ineichen(self.times_utc[sl], loc.latitude_deg, loc.longitude_deg, loc.elevation_m,
                                  90.0 - self.sun_apparent_elevation_deg[sl], self.linke_turbidity)

    def _irradiance_row(self, i: int) -> dict:
        """Frame ``i``'s irradiance, computed a block of frames at a time (a page of a big job costs a block)."""
        if self.location is None:
            return {c: None for c in IRRADIANCE_COLUMNS}
        if "irradiance" in self.__dict__:
            irr, j = self.__dict__["irradiance"], i
        else:
            blocks = self.__dict__.setdefault("_irradiance_blocks", {})
            b = i // IRRADIANCE_BLOCK
            if b not in blocks:
                if len(blocks) > 64:
                    blocks.clear()
                blocks[b] = self._irradiance_of(slice(b * IRRADIANCE_BLOCK, (b + 1) * IRRADIANCE_BLOCK))
            irr, j = blocks[b], i - b * IRRADIANCE_BLOCK
        return {c: round(float(irr[c].iat[j]), 3) for c in IRRADIANCE_COLUMNS}

    @cached_property
    def sun_up(self) -> np.ndarray:
        return self.sun_apparent_elevation_deg > 0.0

    @cached_property
    def sun_direction_enu(self) -> np.ndarray:
        """Unit vectors towards the sun in the scene's ENU frame, shape ``(N, 3)``."""
        return sun_direction_enu(self.sun_azimuth_scene_deg, self.sun_apparent_elevation_deg)

    def select(self, keep: np.ndarray) -> "FramePlan":
        """The frames where ``keep`` (a boolean or index array) says so."""
        scalars = ("location", "linke_turbidity")
        return FramePlan(**{f: getattr(self, f) if f in scalars or getattr(self, f) is None else getattr(self, f)[keep]
                            for f in self.__dataclass_fields__})

    @classmethod
    def for_known_suns(cls, suns: list[tuple[float, float]], start_utc: str = "2012-06-23T20:00:00Z",
                       timezone: str = "America/Mexico_City") -> "FramePlan":
        """A plan whose frames have the given (scene azimuth, apparent elevation) suns, degrees,
        a minute apart: for rendering under chosen suns (tests, the benchmark)."""
        n = len(suns)
        t = pd.date_range(start_utc, periods=n, freq="60s")
        az = np.array([s[0] for s in suns], float)
        el = np.array([s[1] for s in suns], float)
        return cls(times_utc=t, times_local=t.tz_convert(timezone), sun_azimuth_deg=az, sun_elevation_deg=el,
                   sun_apparent_elevation_deg=el, magnetic_declination_deg=np.zeros(n), sun_azimuth_scene_deg=az)

    def row(self, i: int) -> dict:
        """The contract's frame-table columns for frame ``i``."""
        sky = self._irradiance_row(i)
        return {
            "index": i,
            "time_utc": _iso_utc(self.times_utc[i]),
            "time_local": self.times_local[i].isoformat(),
            "sun_azimuth_deg": round(float(self.sun_azimuth_deg[i]), 6),
            "sun_elevation_deg": round(float(self.sun_elevation_deg[i]), 6),
            "sun_apparent_elevation_deg": round(float(self.sun_apparent_elevation_deg[i]), 6),
            "magnetic_declination_deg": round(float(self.magnetic_declination_deg[i]), 6),
            "sun_azimuth_scene_deg": round(float(self.sun_azimuth_scene_deg[i]), 6),
            **sky,
            **self._footage_row(i),
        }

    def _footage_row(self, i: int) -> dict:
        if self.footage_frame is None:
            return {"footage_frame": None, "footage_time_utc": None}
        return {"footage_frame": int(self.footage_frame[i]),
                "footage_time_utc": _iso_utc(pd.Timestamp(int(self.footage_time_ns[i]), unit="ns", tz="UTC"))}


IRRADIANCE_COLUMNS = ["dni_w_m2", "dhi_w_m2", "ghi_w_m2"]
"""Clear-sky irradiance at each frame (Ineichen), W/m²."""
IRRADIANCE_BLOCK = 4096
"""Frames whose irradiance is computed together when rows are read one by one."""

SUN_COLUMNS = [
    "index",
    "time_utc",
    "time_local",
    "sun_azimuth_deg",
    "sun_elevation_deg",
    "sun_apparent_elevation_deg",
    "magnetic_declination_deg",
    "sun_azimuth_scene_deg",
    *IRRADIANCE_COLUMNS,
    "footage_frame",
    "footage_time_utc",
]


def _iso_utc(t: pd.Timestamp) -> str:
    return t.tz_convert("UTC").isoformat().replace("+00:00", "Z")


@dataclass(frozen=True)
class TimeSelection:
    """The instants a ``time`` selects, in order, after ``clock_offset_s`` and the daily window.

    Attributes
    ----------
    times_utc, times_local : pandas.DatetimeIndex
        The corrected instants (the sun's), UTC and in ``location.timezone``.
    footage_frame : numpy.ndarray or None
        For a footage-timed ``time``: each instant's frame number in the footage (int64).
    footage_time_ns : numpy.ndarray or None
        And that frame's instant on the footage's own clock (before ``clock_offset_s``),
        int64 nanoseconds since 1970 UTC.
    """

    times_utc: pd.DatetimeIndex
    times_local: pd.DatetimeIndex
    footage_frame: np.ndarray | None = None
    footage_time_ns: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.times_utc)

    def take(self, keep: np.ndarray) -> "TimeSelection":
        """The instants where ``keep`` (a boolean or index array) says so."""
        return TimeSelection(self.times_utc[keep], self.times_local[keep],
                             None if self.footage_frame is None else self.footage_frame[keep],
                             None if self.footage_time_ns is None else self.footage_time_ns[keep])


def footage_frames(time: TimeFootage, time_utc_ns: np.ndarray, location: Location) -> np.ndarray:
    """The frame numbers a footage-timed ``time`` takes, ascending.

    Parameters
    ----------
    time : TimeFootage
    time_utc_ns : numpy.ndarray
        Every frame's instant on the footage's clock, int64 nanoseconds since 1970 UTC, ascending
        (:attr:`shadowgt.footage.FootageInfo.time_utc_ns`).
    location : Location
        Naive ``start`` and ``end`` are local there.

    Returns
    -------
    numpy.ndarray
        int64 frame numbers: those from ``start`` to ``end``, then every ``every_frames``-th, or
        the first at or after each multiple of ``every_s`` from the first taken.
    """
    ns = np.asarray(time_utc_ns, dtype=np.int64)
    start, end = footage_bounds(location, time)
    a = 0 if start is None else int(np.searchsorted(ns, pd.Timestamp(start).value, side="left"))
    b = len(ns) if end is None else int(np.searchsorted(ns, pd.Timestamp(end).value, side="right"))
    frames = np.arange(a, max(a, b), dtype=np.int64)
    if time.every_frames is not None:
        return frames[::time.every_frames]
    if time.every_s is not None and len(frames):
        # The first frame in each every_s-long bucket from the first frame taken is the first
        # frame at or after each multiple (an empty bucket, a gap, takes the frame after it).
        step = max(1, round(time.every_s * 1e9))
        bucket = (ns[frames] - ns[frames[0]]) // step
        first = np.ones(len(frames), dtype=bool)
        first[1:] = bucket[1:] != bucket[:-1]
        return frames[first]
    return frames


def form_instants(location: Location, time, footage=None) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """A ``time``'s instants before the daily window: UTC nanoseconds with ``clock_offset_s`` added,
    and for footage each one's frame number and footage-clock instant.

    Raises
    ------
    RequestFieldError
        Naming the field under ``time`` (see :func:`~shadowgt.request.time.check_time`); for
        footage, instants that ``clock_offset_s`` moves out of the years that can be planned.
    """
    frames = own = None
    if isinstance(time, TimeRange):
        start_dt, end_dt = check_time_range(location, time)
        start = pd.Timestamp(start_dt).tz_convert("UTC")
        end = pd.Timestamp(end_dt).tz_convert("UTC")
        step = pd.Timedelta(seconds=time.step_s)
        n = int((end - start) // step) + 1
        ns = start.value + np.arange(n, dtype=np.int64) * step.value
    elif isinstance(time, TimeInstants):
        ns = instants_utc_ns(location, time)
    else:
        if footage is None:
            raise ValueError("a footage-timed time needs its footage's frame times: footage= (a FootageInfo; "
                             "shadowgt.footage.reference.local_footage finds it)")
        all_ns = np.asarray(footage.time_utc_ns, dtype=np.int64)
        frames = footage_frames(time, all_ns, location)
        own = all_ns[frames]
        ns = own
    offset = time.offset_ns
    if offset:
        lo, hi = pd.Timestamp(f"{limits.MIN_TIME_YEAR}-01-01", tz="UTC"), pd.Timestamp(f"{limits.MAX_TIME_YEAR}-12-31T23:59:59", tz="UTC")
        if len(ns) and (int(ns[0]) + offset < lo.value or int(ns[-1]) + offset > hi.value):
            raise RequestFieldError(("time", "clock_offset_s"),
                                    f"moves the instants out of the years {limits.MIN_TIME_YEAR} to "
                                    f"{limits.MAX_TIME_YEAR} (frames are planned in nanoseconds)")
        ns = ns + offset
    return ns, frames, own


def select_instants(location: Location, time, footage=None) -> TimeSelection:
    """The instants of any form of ``time`` at a place, with ``clock_offset_s`` and the daily window.

    Parameters
    ----------
    location : Location
    time : TimeRange or TimeInstants or TimeFootage
    footage : FootageInfo, optional
        The footage of a footage-timed ``time`` (its ``time_utc_ns``).

    Returns
    -------
    TimeSelection
    """
    ns, frames, own = form_instants(location, time, footage)
    times_utc = pd.DatetimeIndex(ns, tz="UTC")
    times_local = times_utc.tz_convert(location.timezone)
    sel = TimeSelection(times_utc, times_local, frames, own)
    window = time.window_clock()
    if window is not None:
        a, b = window
        # Nanoseconds since local midnight, wall clock (a DST day still runs 00:00-24:00 on the wall),
        # in integers: one array of a million frames' wall clock, not four of hours, minutes, ….
        day_ns = 86_400 * 10**9
        tod = np.mod(times_local.tz_localize(None).asi8, day_ns)

        def clock_ns(t) -> int:
            return ((t.hour * 60 + t.minute) * 60 + t.second) * 10**9 + t.microsecond * 1000

        sa, sb = clock_ns(a), clock_ns(b)
        keep = (tod >= sa) & (tod < sb) if sa < sb else (tod >= sa) | (tod < sb)
        del tod
        sel = sel.take(keep)
    return sel


def plan_times(location: Location, time, footage=None) -> tuple[pd.DatetimeIndex, pd.DatetimeIndex]:
    """The corrected UTC and local instants of any form of ``time`` (:func:`select_instants`)."""
    sel = select_instants(location, time, footage)
    return sel.times_utc, sel.times_local


def plan_frames(request: JobRequest, *, max_frames: int = limits.MAX_FRAMES_PER_JOB, footage=None) -> FramePlan:
    """The job's frames and the sun at each (see :func:`plan_sun`)."""
    plan = plan_sun(request.location, request.time, max_frames=max_frames, footage=footage)
    tl = request.scene.lighting.linke_turbidity
    if tl is not None:
        from dataclasses import replace

        plan = replace(plan, linke_turbidity=tl)
    return plan


def plan_sun(location: Location, time_range, *, max_frames: int = limits.MAX_FRAMES_PER_JOB,
             footage=None) -> FramePlan:
    """The frames of any form of ``time`` at a place, and the sun at each.

    Parameters
    ----------
    location : Location
    time_range : TimeRange or TimeInstants or TimeFootage
    max_frames : int
    footage : FootageInfo, optional
        A footage-timed ``time``'s footage.

    Raises
    ------
    RequestFieldError
        When the plan has more than ``max_frames`` frames (names ``time``).
    """
    sel = select_instants(location, time_range, footage)
    if len(sel) > max_frames:
        raise RequestFieldError(
            ("time",), f"the request makes {len(sel)} frames; at most {max_frames} are allowed per job"
        )
    plan = plan_at_times(location, sel.times_utc, sel.times_local)
    if sel.footage_frame is not None:
        plan = dataclasses.replace(plan, footage_frame=sel.footage_frame, footage_time_ns=sel.footage_time_ns)
    if time_range.skip_night:
        plan = plan.select(plan.sun_up)
    return plan


def plan_at_times(location: Location, times_utc: pd.DatetimeIndex,
                  times_local: pd.DatetimeIndex | None = None) -> FramePlan:
    """The sun at given instants (UTC, tz-aware): a slice of a job's frames is planned
    from its stored instants alone (:mod:`shadowgt.timeline`), without the rest."""
    loc = location
    if times_local is None:
        times_local = times_utc.tz_convert(loc.timezone)
    sun = spa_sun_position(
        times_utc,
        loc.latitude_deg,
        loc.longitude_deg,
        loc.elevation_m,
        pressure_pa=loc.pressure_pa,
        temperature_c=loc.temperature_c,
    )
    if loc.north_reference is NorthReference.magnetic and len(times_utc):
        decl = wmm_declination_deg(decimal_year(times_utc), loc.latitude_deg, loc.longitude_deg, loc.elevation_m)
    else:
        decl = np.zeros(len(times_utc))
    return FramePlan(
        times_utc=times_utc,
        times_local=times_local,
        sun_azimuth_deg=sun.azimuth_deg,
        sun_elevation_deg=sun.elevation_deg,
        sun_apparent_elevation_deg=sun.apparent_elevation_deg,
        magnetic_declination_deg=decl,
        sun_azimuth_scene_deg=np.mod(sun.azimuth_deg - decl, 360.0),
        location=location,
    )

