"""Frame planning: which instants a job renders, and the sun at each.

Frames are stepped in UTC from start to end inclusive, so a DST change neither
drops nor repeats a frame; the daily window is applied in local wall time; with
``skip_night`` frames whose sun is at or below the horizon are dropped. All of
it is vectorised: tens of thousands of frames plan in a fraction of a second.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pandas as pd

from shadowgt import settings as limits
from shadowgt.models import JobRequest, Location, NorthReference, RequestFieldError, TimeRange, check_time_range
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
        return FramePlan(**{f: getattr(self, f) if f in scalars else getattr(self, f)[keep]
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
        }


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
]


def _iso_utc(t: pd.Timestamp) -> str:
    return t.tz_convert("UTC").isoformat().replace("+00:00", "Z")


def plan_times(location: Location, time_range: TimeRange) -> tuple[pd.DatetimeIndex, pd.DatetimeIndex]:
    """UTC instants from start to end inclusive, then the daily window in local time."""
    start_dt, end_dt = check_time_range(location, time_range)
    start = pd.Timestamp(start_dt).tz_convert("UTC")
    end = pd.Timestamp(end_dt).tz_convert("UTC")
    step = pd.Timedelta(seconds=time_range.step_s)
    n = int((end - start) // step) + 1
    offsets = np.arange(n, dtype=np.int64) * step.value
    times_utc = pd.DatetimeIndex(start.value + offsets, tz="UTC")
    times_local = times_utc.tz_convert(location.timezone)
    window = time_range.window_clock()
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
        times_utc, times_local = times_utc[keep], times_local[keep]
    return times_utc, times_local


def plan_frames(request: JobRequest, *, max_frames: int = limits.MAX_FRAMES_PER_JOB) -> FramePlan:
    """The job's frames and the sun at each (see :func:`plan_sun`)."""
    plan = plan_sun(request.location, request.time, max_frames=max_frames)
    tl = request.scene.lighting.linke_turbidity
    if tl is not None:
        from dataclasses import replace

        plan = replace(plan, linke_turbidity=tl)
    return plan


def plan_sun(location: Location, time_range: TimeRange, *, max_frames: int = limits.MAX_FRAMES_PER_JOB) -> FramePlan:
    """The frames of a time range at a place, and the sun at each.

    Raises
    ------
    RequestFieldError
        When the plan has more than ``max_frames`` frames (names ``time``).
    """
    times_utc, times_local = plan_times(location, time_range)
    if len(times_utc) > max_frames:
        raise RequestFieldError(
            ("time",), f"the request makes {len(times_utc)} frames; at most {max_frames} are allowed per job"
        )
    plan = plan_at_times(location, times_utc, times_local)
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

