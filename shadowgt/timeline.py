"""A job's timeline: its planned instants, stored once, and any slice of its plan on demand.

Planning a million frames' sun positions takes seconds; a chunk of 24 frames or a page of
the frame table needs only its own. The POST stores the job's UTC instants (8 bytes a frame,
``frames_utc.npy`` in the job's folder, memory-mapped by readers); a chunk, a page or a
streamed frame table then plans only the frames it needs (:func:`plan_slice`).

Without ``skip_night`` the instants come from the time range and the daily window alone,
no sun (a year at 30 s steps in about 0.1 s); with ``skip_night`` the whole plan's sun is
computed once at the POST to know which frames are kept.
"""

from __future__ import annotations

import dataclasses

import io
from typing import Iterator

import numpy as np
import pandas as pd

from shadowgt import settings as limits
from shadowgt.models import JobRequest, Location, RequestFieldError
from shadowgt.plan import IRRADIANCE_COLUMNS, FramePlan, plan_at_times, plan_times
from shadowgt.sun import spa_sun_position
from shadowgt.store import FrameStore, atomic_write

TIMELINE_FILE = "frames_utc.npy"
"""The job's frame instants: int64 nanoseconds since the epoch, UTC, one a frame."""


def planned_instants(request: JobRequest, *, max_frames: int = limits.MAX_FRAMES_PER_JOB) -> pd.DatetimeIndex:
    """The UTC instants of the job's frames, in order (the sun only when ``skip_night`` needs it).

    Raises
    ------
    RequestFieldError
        When there are more than ``max_frames`` frames (names ``time``).
    """
    if request.time.skip_night:
        times_utc = daylight_instants(request)
    else:
        times_utc, _ = plan_times(request.location, request.time)
    if len(times_utc) > max_frames:
        raise RequestFieldError(
            ("time",), f"the request makes {len(times_utc)} frames; at most {max_frames} are allowed per job"
        )
    return times_utc


COARSE_STEP_S = 1800.0
"""Step of the coarse SPA grid that sorts frames into day and night (``skip_night``)."""
BAND_LOW_DEG, BAND_HIGH_DEG = -1.25, 0.4
"""Frames whose interpolated geometric elevation lies in this band get their own SPA. Above it
the sun is up (refraction only lifts it); below it, under SPA's refraction cut-off of -0.83°, the
apparent elevation is the geometric one. Linear interpolation over Δt errs by at most
Δt²/8 · |d²e/dt²|; near the horizon |d²e/dt²| ≤ ω² (ω = 360°/day, in radians 0.0044/min), so over
30 minutes by at most 0.12°: the band keeps more than twice that on both sides."""


def daylight_instants(request: JobRequest) -> pd.DatetimeIndex:
    """The planned instants whose apparent sun is above the horizon: exactly what
    :func:`shadowgt.plan.plan_frames` keeps with ``skip_night``, without the sun of every frame.

    The sun is computed (SPA) on a 30-minute grid and interpolated; only frames near the horizon
    get their exact SPA. A year at 30 s steps then needs about 18,000 + 12,000 sun positions
    instead of 1,051,200.
    """
    loc = request.location
    times_utc, _ = plan_times(loc, request.time)
    if len(times_utc) == 0:
        return times_utc

    def sun(times: pd.DatetimeIndex):
        return spa_sun_position(times, loc.latitude_deg, loc.longitude_deg, loc.elevation_m,
                                pressure_pa=loc.pressure_pa, temperature_c=loc.temperature_c)

    ns = times_utc.asi8
    step = int(COARSE_STEP_S * 1e9)
    grid = np.arange(ns[0], ns[-1] + step, step, dtype=np.int64)
    if len(grid) >= len(ns) // 4:  # little to save: every frame's own sun
        return times_utc[sun(times_utc).apparent_elevation_deg > 0.0]
    approx = np.interp(ns.astype(np.float64), grid.astype(np.float64),
                       sun(pd.DatetimeIndex(grid, tz="UTC")).elevation_deg)
    keep = approx > BAND_HIGH_DEG
    band = np.flatnonzero((approx >= BAND_LOW_DEG) & (approx <= BAND_HIGH_DEG))
    if band.size:
        keep[band] = sun(times_utc[band]).apparent_elevation_deg > 0.0
    return times_utc[keep]


def timeline_path(store: FrameStore):
    return store.root / TIMELINE_FILE


def write_timeline(store: FrameStore, times_utc: pd.DatetimeIndex) -> None:
    """Store the instants (atomically) in the job's folder."""
    buf = io.BytesIO()
    np.save(buf, np.asarray(times_utc.asi8, dtype=np.int64), allow_pickle=False)
    atomic_write(timeline_path(store), buf.getvalue())


class _Shifted:
    """An array indexed by global frame index although it holds only frames ``first…``."""

    def __init__(self, values: np.ndarray, first: int):
        self.values = values
        self.first = first

    def __getitem__(self, key):
        if isinstance(key, slice):
            a = None if key.start is None else key.start - self.first
            b = None if key.stop is None else key.stop - self.first
            return self.values[a:b:key.step]
        if isinstance(key, (int, np.integer)):
            return self.values[int(key) - self.first]
        return self.values[np.asarray(key) - self.first]

    def __len__(self) -> int:
        return self.first + len(self.values)


class PlanSlice:
    """Frames ``first`` to ``stop - 1`` of a job's plan, read with the job's frame indices.

    What :class:`shadowgt.pipeline.FrameRenderer` reads of a plan (``sun_up``,
    ``sun_direction_enu``, ``sun_apparent_elevation_deg``) answers for those indices; ``plan``
    is the slice itself (index 0 = frame ``first``).
    """

    def __init__(self, plan: FramePlan, first: int):
        self.plan = plan
        self.first = first
        self.stop = first + len(plan)
        self.sun_up = _Shifted(plan.sun_up, first)
        self.sun_direction_enu = _Shifted(plan.sun_direction_enu, first)
        self.sun_apparent_elevation_deg = _Shifted(plan.sun_apparent_elevation_deg, first)
        self.sun_elevation_deg = _Shifted(plan.sun_elevation_deg, first)
        self.sun_azimuth_deg = _Shifted(plan.sun_azimuth_deg, first)
        self.sun_azimuth_scene_deg = _Shifted(plan.sun_azimuth_scene_deg, first)

    def __len__(self) -> int:
        return self.stop

    def row(self, i: int) -> dict:
        row = self.plan.row(i - self.first)
        row["index"] = i
        return row


class Timeline:
    """The stored instants of one job; ``len`` is its frame count.

    Parameters
    ----------
    store : FrameStore
        The job's folder (``frames_utc.npy`` is memory-mapped from it).
    location : Location
        The job's place (the sun of any slice is computed for it).
    request : JobRequest, optional
        Plans the instants when the folder has none (a job stored before timelines).
    linke_turbidity : float, optional
        The request's ``scene.lighting.linke_turbidity`` (None: pvlib's monthly climatology), for
        the irradiance columns; a ``request`` gives its own.
    """

    def __init__(self, store: FrameStore, location: Location, request: JobRequest | None = None, *,
                 linke_turbidity: float | None = None):
        self.location = location
        self.linke_turbidity = linke_turbidity if request is None else request.scene.lighting.linke_turbidity
        path = timeline_path(store)
        if path.is_file() or request is None:
            self._ns = np.load(path, mmap_mode="r", allow_pickle=False)
        else:
            self._ns = np.asarray(planned_instants(request, max_frames=2**62).asi8)

    def __len__(self) -> int:
        return int(self._ns.shape[0])

    def plan_slice(self, first: int, stop: int) -> PlanSlice:
        first = max(0, min(first, len(self)))
        stop = max(first, min(stop, len(self)))
        times = pd.DatetimeIndex(np.array(self._ns[first:stop], dtype=np.int64), tz="UTC")
        plan = plan_at_times(self.location, times)
        if self.linke_turbidity is not None:
            plan = dataclasses.replace(plan, linke_turbidity=self.linke_turbidity)
        return PlanSlice(plan, first)

    def rows(self, first: int, stop: int) -> list[dict]:
        """The sun columns of the frame table for frames ``first…stop - 1`` (see :meth:`FramePlan.row`)."""
        sl = self.plan_slice(first, stop)
        return sun_rows(sl.plan, sl.first)

    def blocks(self, first: int = 0, stop: int | None = None,
               block: int = limits.FRAMES_BLOCK) -> Iterator[tuple[int, int]]:
        stop = len(self) if stop is None else min(stop, len(self))
        for a in range(first, stop, block):
            yield a, min(a + block, stop)


def sun_rows(plan: FramePlan, first: int = 0) -> list[dict]:
    """:meth:`FramePlan.row` for every frame of ``plan``, vectorised (frame ``k`` is index ``first + k``).

    Whole-second instants are formatted by numpy (what pandas' ``isoformat`` writes for them);
    others fall back to :meth:`FramePlan.row`.
    """
    n = len(plan)
    if n == 0:
        return []
    ns = plan.times_utc.asi8
    if (ns % 1_000_000_000).any():
        return [dict(plan.row(k), index=first + k) for k in range(n)]
    utc = np.datetime_as_string(ns.astype("datetime64[ns]"), unit="s")
    local_naive = plan.times_local.tz_localize(None).asi8
    local = np.datetime_as_string(local_naive.astype("datetime64[ns]"), unit="s")
    offsets_s = (local_naive - ns) // 1_000_000_000
    suffix = {int(o): _offset_text(int(o)) for o in np.unique(offsets_s)}
    cols = {name: [round(v, 6) for v in np.asarray(getattr(plan, name), dtype=float).tolist()]
            for name in ("sun_azimuth_deg", "sun_elevation_deg", "sun_apparent_elevation_deg",
                         "magnetic_declination_deg", "sun_azimuth_scene_deg")}
    off = offsets_s.tolist()
    irr = plan.irradiance
    sky = ({c: [round(v, 3) for v in irr[c].to_numpy(dtype=float).tolist()] for c in IRRADIANCE_COLUMNS}
           if irr is not None else {c: [None] * n for c in IRRADIANCE_COLUMNS})
    return [{
        "index": first + k,
        "time_utc": f"{utc[k]}Z",
        "time_local": f"{local[k]}{suffix[off[k]]}",
        "sun_azimuth_deg": cols["sun_azimuth_deg"][k],
        "sun_elevation_deg": cols["sun_elevation_deg"][k],
        "sun_apparent_elevation_deg": cols["sun_apparent_elevation_deg"][k],
        "magnetic_declination_deg": cols["magnetic_declination_deg"][k],
        "sun_azimuth_scene_deg": cols["sun_azimuth_scene_deg"][k],
        **{c: sky[c][k] for c in IRRADIANCE_COLUMNS},
    } for k in range(n)]


def _offset_text(seconds: int) -> str:
    # pandas writes "+00:00" for UTC and "+HH:MM" (with ":SS" when there are seconds) otherwise.
    sign = "-" if seconds < 0 else "+"
    s = abs(seconds)
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{sign}{h:02d}:{m:02d}" + (f":{sec:02d}" if sec else "")


def table_rows(sun: list[dict], status: np.ndarray, shadow_pixels: np.ndarray, reused_from: np.ndarray,
               errors: dict[int, str]) -> list[dict]:
    """The frame table's rows: ``sun`` (from :meth:`Timeline.rows`) with each frame's result.

    ``status`` holds result codes (0 pending, 1 done, 2 failed), ``reused_from`` -1 for a
    frame rendered itself; arrays are aligned with ``sun``.
    """
    names = ("pending", "done", "failed")
    st = status.tolist()
    px = shadow_pixels.tolist()
    ru = reused_from.tolist()
    for k, row in enumerate(sun):
        i = row["index"]
        row["shadow_pixels"] = px[k]
        row["status"] = names[st[k]]
        row["error"] = errors.get(i, "")
        row["reused_from"] = None if ru[k] < 0 else ru[k]
    return sun
