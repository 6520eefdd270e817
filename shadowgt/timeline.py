"""A job's timeline: its planned instants, stored once, and any slice of its plan on demand.

Planning a million frames' sun positions takes seconds; a chunk of 24 frames or a page of
the frame table needs only its own. The POST stores the job's UTC instants (8 bytes a frame,
``frames_utc.npy`` in the job's folder, memory-mapped by readers); a chunk, a page or a
streamed frame table then plans only the frames it needs (:func:`plan_slice`).

Without ``skip_night`` the instants come from the time (a range, a list, a footage's clock),
``clock_offset_s`` and the daily window alone, no sun (a year at 30 s steps in about 0.1 s); with
``skip_night`` the whole plan's sun is computed once at the POST to know which frames are kept.
A footage-timed job also stores each frame's footage frame number and footage-clock instant
(``footage_frames.npy``), the frame table's ``footage_frame`` and ``footage_time_utc``.
"""

from __future__ import annotations

import dataclasses

import io
from typing import Iterator

import numpy as np
import pandas as pd

from shadowgt import settings as limits
from shadowgt.request import JobRequest, Location, RequestFieldError
from shadowgt.plan import IRRADIANCE_COLUMNS, FramePlan, TimeSelection, _iso_utc, plan_at_times, select_instants
from shadowgt.sun import spa_sun_position
from shadowgt.store import FrameStore, atomic_write

TIMELINE_FILE = "frames_utc.npy"
"""The job's frame instants: int64 nanoseconds since the epoch, UTC, one a frame."""
FOOTAGE_FRAMES_FILE = "footage_frames.npy"
"""A footage-timed job's frames in its footage: int64, shape (N, 2): the footage's frame number, and
that frame's instant on the footage's own clock (nanoseconds since 1970 UTC, before clock_offset_s)."""
FOOTAGE_COLUMNS = ["footage_frame", "footage_time_utc"]
"""The frame table's footage columns: empty (None) for a job not timed by footage."""


def planned_selection(request: JobRequest, *, max_frames: int = limits.MAX_FRAMES_PER_JOB,
                      footage=None) -> TimeSelection:
    """The job's frames' instants, in order (the sun only when ``skip_night`` needs it), and for a
    footage-timed job each one's footage frame.

    Parameters
    ----------
    request : JobRequest
    max_frames : int
    footage : FootageInfo, optional
        The footage of a footage-timed request (its frame times).

    Raises
    ------
    RequestFieldError
        When there are more than ``max_frames`` frames (names ``time``), or naming the field under
        ``time`` (:func:`shadowgt.plan.form_instants`).
    """
    sel = select_instants(request.location, request.time, footage)
    if request.time.skip_night:
        sel = sel.take(daylight_mask(request.location, sel.times_utc))
    if len(sel) > max_frames:
        raise RequestFieldError(
            ("time",), f"the request makes {len(sel)} frames; at most {max_frames} are allowed per job"
        )
    return sel


def planned_instants(request: JobRequest, *, max_frames: int = limits.MAX_FRAMES_PER_JOB,
                     footage=None) -> pd.DatetimeIndex:
    """The UTC instants of the job's frames, in order (see :func:`planned_selection`).

    Raises
    ------
    RequestFieldError
        When there are more than ``max_frames`` frames (names ``time``).
    """
    return planned_selection(request, max_frames=max_frames, footage=footage).times_utc


COARSE_STEP_S = 1800.0
"""Step of the coarse SPA grid that sorts frames into day and night (``skip_night``)."""
BAND_LOW_DEG, BAND_HIGH_DEG = -1.25, 0.4
"""Frames whose interpolated geometric elevation lies in this band get their own SPA. Above it
the sun is up (refraction only lifts it); below it, under SPA's refraction cut-off of -0.83°, the
apparent elevation is the geometric one. Linear interpolation over Δt errs by at most
Δt²/8 · |d²e/dt²|; near the horizon |d²e/dt²| ≤ ω² (ω = 360°/day, in radians 0.0044/min), so over
30 minutes by at most 0.12°: the band keeps more than twice that on both sides."""


def daylight_instants(request: JobRequest, footage=None) -> pd.DatetimeIndex:
    """The planned instants whose apparent sun is above the horizon: exactly what
    :func:`shadowgt.plan.plan_frames` keeps with ``skip_night`` (see :func:`daylight_mask`)."""
    times_utc = select_instants(request.location, request.time, footage).times_utc
    return times_utc[daylight_mask(request.location, times_utc)]


def daylight_mask(loc: Location, times_utc: pd.DatetimeIndex) -> np.ndarray:
    """Whether the apparent sun is above the horizon at each of ``times_utc`` (ascending), without the
    sun of every instant.

    The sun is computed (SPA) on a 30-minute grid and interpolated; only instants near the horizon
    get their exact SPA. A year at 30 s steps then needs about 18,000 + 12,000 sun positions
    instead of 1,051,200.
    """
    if len(times_utc) == 0:
        return np.zeros(0, dtype=bool)

    def sun(times: pd.DatetimeIndex):
        return spa_sun_position(times, loc.latitude_deg, loc.longitude_deg, loc.elevation_m,
                                pressure_pa=loc.pressure_pa, temperature_c=loc.temperature_c)

    ns = times_utc.asi8
    step = int(COARSE_STEP_S * 1e9)
    grid = np.arange(ns[0], ns[-1] + step, step, dtype=np.int64)
    if len(grid) >= len(ns) // 4:  # little to save: every frame's own sun
        return np.asarray(sun(times_utc).apparent_elevation_deg > 0.0)
    approx = np.interp(ns.astype(np.float64), grid.astype(np.float64),
                       sun(pd.DatetimeIndex(grid, tz="UTC")).elevation_deg)
    keep = approx > BAND_HIGH_DEG
    band = np.flatnonzero((approx >= BAND_LOW_DEG) & (approx <= BAND_HIGH_DEG))
    if band.size:
        keep[band] = sun(times_utc[band]).apparent_elevation_deg > 0.0
    return keep


def timeline_path(store: FrameStore):
    return store.root / TIMELINE_FILE


def write_timeline(store: FrameStore, times: "pd.DatetimeIndex | TimeSelection") -> None:
    """Store the instants (atomically) in the job's folder; a selection's footage frames beside them."""
    times_utc = times.times_utc if isinstance(times, TimeSelection) else times
    if isinstance(times, TimeSelection) and times.footage_frame is not None:
        pairs = np.stack([np.asarray(times.footage_frame, np.int64), np.asarray(times.footage_time_ns, np.int64)],
                         axis=1)
        atomic_write(store.root / FOOTAGE_FRAMES_FILE, _npy(pairs))
    atomic_write(timeline_path(store), _npy(np.asarray(times_utc.asi8, dtype=np.int64)))


def stored_footage_frames(store: FrameStore) -> np.ndarray | None:
    """A footage-timed job's frames' footage frame numbers (int64, in job order); None for another job."""
    path = store.root / FOOTAGE_FRAMES_FILE
    if not path.is_file():
        return None
    return np.array(np.load(path, mmap_mode="r", allow_pickle=False)[:, 0], dtype=np.int64)


def _npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=False)
    return buf.getvalue()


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
        self.footage_frame = None if plan.footage_frame is None else _Shifted(plan.footage_frame, first)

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
        footage = store.root / FOOTAGE_FRAMES_FILE
        self._footage = np.load(footage, mmap_mode="r", allow_pickle=False) if footage.is_file() else None

    @property
    def footage_timed(self) -> bool:
        """Whether the job's frames are a footage's (``footage_frames.npy`` is stored)."""
        return self._footage is not None

    def footage_frames(self, first: int = 0, stop: int | None = None) -> np.ndarray:
        """The footage frame numbers of frames ``first…stop - 1`` (int64); empty when not footage-timed."""
        if self._footage is None:
            return np.zeros(0, dtype=np.int64)
        return np.array(self._footage[first:stop, 0], dtype=np.int64)

    def __len__(self) -> int:
        return int(self._ns.shape[0])

    def plan_slice(self, first: int, stop: int) -> PlanSlice:
        first = max(0, min(first, len(self)))
        stop = max(first, min(stop, len(self)))
        times = pd.DatetimeIndex(np.array(self._ns[first:stop], dtype=np.int64), tz="UTC")
        plan = plan_at_times(self.location, times)
        if self.linke_turbidity is not None:
            plan = dataclasses.replace(plan, linke_turbidity=self.linke_turbidity)
        if self._footage is not None:
            pairs = np.array(self._footage[first:stop], dtype=np.int64).reshape(-1, 2)
            plan = dataclasses.replace(plan, footage_frame=pairs[:, 0], footage_time_ns=pairs[:, 1])
        return PlanSlice(plan, first)

    def rows(self, first: int, stop: int) -> list[dict]:
        """The sun and footage columns of the frame table for frames ``first…stop - 1`` (see
        :meth:`FramePlan.row`, :data:`FOOTAGE_COLUMNS`)."""
        sl = self.plan_slice(first, stop)
        rows = sun_rows(sl.plan, sl.first)
        if self._footage is None:
            for row in rows:
                row["footage_frame"] = row["footage_time_utc"] = None
            return rows
        pairs = np.array(self._footage[sl.first:sl.first + len(rows)], dtype=np.int64)
        own = pd.DatetimeIndex(pairs[:, 1], tz="UTC") if len(rows) else []
        for row, (frame, _), t in zip(rows, pairs.tolist(), own):
            row["footage_frame"] = frame
            row["footage_time_utc"] = _iso_utc(t)
        return rows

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
