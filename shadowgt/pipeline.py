"""Render planned frames into masks and images: the core of a job.

``FrameRenderer`` takes a validated request, its frame plan and the indices to
do; it groups daylight frames into batches (one POV-Ray process each, or a few),
runs several batches at once, asks each kind of truth the request asks for
(:mod:`shadowgt.truth`) which passes it needs, renders them
(:mod:`shadowgt.passes`: packed, windowed, side by side) and hands each kind its
results, whose files it then stores. A batch that fails is split and its frames
retried one by one, so one bad frame fails alone, with POV-Ray's reason. Frames
whose sun is at or below the horizon get each kind's night files and no render.
The pipeline knows no kind of truth by name.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from enum import Enum
from typing import Callable, Iterable

import numpy as np

from shadowgt import settings as cfg
from shadowgt.errors import RenderCanceled, RenderError, StorageError
from shadowgt.request import JobRequest
from shadowgt.passes import (  # noqa: F401  (CANVAS_SUPERSAMPLE … are imported from here too)
    CANVAS_SUPERSAMPLE,
    GBUFFER_CACHE_DIR,
    RenderJob,
    merge_frame_passes,
    render_cast_shadows,
    render_mask_passes,
    rendered_passes,
    window_scene,
)
from shadowgt.plan import FramePlan
from shadowgt.povray import PovrayRunner
from shadowgt.region import reuse_keyframes, shadow_tip_pixels
from shadowgt.scene import Pass
from shadowgt.store import FrameStore, atomic_write
from shadowgt import truth
from shadowgt.truth import Frame, TruthKind
from shadowgt.shading import ImagesMethod


FRAME_ATTEMPTS = 2
"""Tries of a single frame before it is marked failed (after its batch failed)."""


class FrameStatus(str, Enum):
    pending = "pending"
    done = "done"
    failed = "failed"


@dataclass(frozen=True)
class FrameResult:
    index: int
    status: FrameStatus
    shadow_pixels: int = 0
    """The frame table's column from the cast-shadow kind (:mod:`shadowgt.truth.cast`)."""
    error: str = ""
    reused_from: int | None = None
    """The rendered frame whose files this one reuses (``output.reuse_tolerance_px``)."""


class FrameRenderer:
    """Renders frames of one job into a :class:`FrameStore`.

    Parameters
    ----------
    request, plan, store
        The validated request, its frame plan (or a chunk's slice of it) and where the files go.
    runner : PovrayRunner, optional
        Runs POV-Ray (default: one with the default settings).
    processes : int, optional
        POV-Ray processes at once (default :func:`shadowgt.settings.default_render_processes`).
    frames_per_process : int
        Most POV-Ray frames a batch (one process) holds.
    trace_only_shadow_region : bool
        False traces every pixel of every pass (the benchmark measures what the region saves).
    exposure : float, optional
        Clear-sky images: the whole sequence's exposure (:func:`shadowgt.daylight.sequence_exposure`);
        None computes it from ``plan``, right when ``plan`` is the whole sequence, not a chunk's slice.
    images_method : ImagesMethod or str, optional
        Deferred or direct images (:func:`shadowgt.truth.images.resolve_images_method`).
    region_as_window : bool
        True renders a shadow region as an image of its own size through a camera narrowed to it
        (same rays); False renders the whole frame size with POV-Ray's ``+SR/+ER/+SC/+EC`` (which still
        allocates, writes and hands back every pixel: about a third of a mask frame's CPU).
    max_windows : int
        Most windows (POV-Ray processes) a batch's shadow region is traced in (1: its bounding box).
    convex_region : bool
        False keeps every caster's whole shadow volume in the region, convex or not (the benchmark's knob).
    suns_per_frame : int
        Suns whose exact-mask passes share one POV-Ray frame (:func:`render_mask_passes`; 1: a frame a sun).
    footage : FootageRef, optional
        A footage-timed request's footage (:mod:`shadowgt.truth.overlay` decodes its frames); None finds
        it from the request (a file path, or an id in the data directory).

    The job's rendering state (:attr:`job`: scene, canvas, lighting, knobs) and the kinds' own
    (``images_method``, ``gbuffer``, ``object_ids``, ``disc_radius_deg`` …) read through the renderer.
    """

    def __init__(
        self,
        request: JobRequest,
        plan: FramePlan,
        store: FrameStore,
        *,
        runner: PovrayRunner | None = None,
        processes: int | None = None,
        frames_per_process: int = cfg.FRAMES_PER_POVRAY_PROCESS,
        trace_only_shadow_region: bool = True,
        exposure: float | None = None,
        images_method: ImagesMethod | str | None = None,
        region_as_window: bool = True,
        max_windows: int = cfg.REGION_MAX_WINDOWS,
        convex_region: bool = True,
        suns_per_frame: int = cfg.MASK_SUNS_PER_POVRAY_FRAME,
        footage=None,
    ):
        self.request = request
        self.plan = plan
        self.store = store
        self.runner = runner or PovrayRunner()
        self.processes = processes or cfg.default_render_processes()
        self.frames_per_process = max(1, frames_per_process)
        self.job = RenderJob(request, plan, store, self.runner, processes=self.processes,
                             trace_only_shadow_region=trace_only_shadow_region, exposure=exposure,
                             region_as_window=region_as_window, max_windows=max_windows,
                             convex_region=convex_region, suns_per_frame=suns_per_frame)
        self._bound = [kind(self.job, {"images_method": images_method, "footage": footage}) for kind in truth.KINDS]
        self.kinds: list[TruthKind] = [k for k in self._bound if type(k).active_for(request)]
        """The kinds of truth the request asks for, in registry order."""
        # Files of the kind that marks a frame done go last.
        self._write_order = sorted(self.kinds, key=lambda k: k.marks_done)
        self._needs = [n for k in self.kinds for n in k.frame_passes()]
        self.passes: list[Pass] = list(dict.fromkeys(n.kind for n in self._needs))
        """The frame passes every daylight frame has."""
        groups = merge_frame_passes(self._needs, region_ok=False, scale=1)
        self._rendered = [p for g in groups.values() for p in rendered_passes(g)]

    def __getattr__(self, name: str):
        # Only reached when ordinary lookup fails: what FrameRenderer held before the kinds of truth had
        # modules of their own (scene, canvas_scale, gbuffer, object_ids …) still reads through it.
        if not name.startswith("_"):
            for owner in (self.__dict__.get("job"), *self.__dict__.get("_bound", ())):
                if owner is not None and (hasattr(type(owner), name) or name in vars(owner)):
                    return getattr(owner, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    # -- one batch -------------------------------------------------------

    def _render_passes(self, indices: list[int]) -> dict[int, Frame]:
        """Render every pass the active kinds need for frames ``indices``, in as few POV-Ray processes as
        the options allow, and hand each kind its sun passes' masks (:meth:`TruthKind.collect`)."""
        frames = {i: Frame(i) for i in indices}
        groups = merge_frame_passes(self._needs, region_ok=self.job.trace_only_shadow_region,
                                    scale=self.job.canvas_scale)
        jobs = self.job.frame_pass_jobs(indices, groups, {i: f.passes for i, f in frames.items()},
                                        {i: f.supersampled for i, f in frames.items()})
        jobs += [lambda kind=kind: self._sun_passes(kind, indices, frames) for kind in self.kinds
                 if kind.asks_sun_passes]
        if len(jobs) == 1:
            jobs[0]()
        else:
            # Different ways need different POV-Ray processes: run them side by side, not one
            # after the other (a process mostly waits).
            with ThreadPoolExecutor(max_workers=len(jobs)) as pool:
                for f in [pool.submit(job) for job in jobs]:
                    f.result()
        return frames

    def _sun_passes(self, kind: TruthKind, indices: list[int], frames: dict[int, Frame]) -> None:
        asked = kind.sun_passes(indices)
        for i, value in kind.collect(indices, asked, self.job.render_sun_passes(asked)).items():
            frames[i].extras[kind.name] = value

    def _write(self, index: int, files_of: dict[TruthKind, list]) -> None:
        for kind in self._write_order:
            for f, data in files_of[kind]:
                atomic_write(f.path(self.store, index), data)

    def _finish_frame(self, frame: Frame) -> FrameResult:
        files_of = {kind: kind.finish(frame) for kind in self.kinds}
        self._write(frame.index, files_of)
        return FrameResult(frame.index, FrameStatus.done, **frame.columns)

    def _night_frame(self, index: int) -> FrameResult:
        self._write(index, {kind: kind.night(index) for kind in self.kinds})
        return FrameResult(index, FrameStatus.done, 0)

    def render_batch(self, indices: list[int]) -> list[FrameResult]:
        """Render a batch; on failure retry its frames one by one, each up to
        ``FRAME_ATTEMPTS`` times, so one bad frame fails alone with its reason."""
        try:
            frames = self._render_passes(indices)
            return [self._finish_frame(frames[i]) for i in indices]
        except RenderError as e:
            if len(indices) > 1:
                return [r for i in indices for r in self.render_batch([i])]
            error = e
        for _ in range(FRAME_ATTEMPTS - 1):
            try:
                frames = self._render_passes(indices)
                return [self._finish_frame(frames[indices[0]])]
            except RenderError as e:
                error = e
        return [FrameResult(indices[0], FrameStatus.failed, 0, str(error))]

    # -- many frames -----------------------------------------------------

    def batches(self, indices: Iterable[int]) -> tuple[list[int], list[list[int]]]:
        """Split indices into night frames and daylight batches."""
        up = self.plan.sun_up
        night = [i for i in indices if not up[i]]
        day = [i for i in indices if up[i]]
        # When POV-Ray renders only cast shadows or exact-mask passes (images deferred or off), k suns
        # share a POV-Ray frame: a batch then holds whole packed frames, and frames_per_process counts
        # POV-Ray frames.
        k = 1
        if self._rendered == [Pass.cast]:
            k = self.job.suns_per_frame
        elif self._rendered == [Pass.mask]:
            k = min(self.job.suns_per_frame, 16)
        n = self.frames_per_process * k
        # Enough batches to keep every process busy, each at most n frames; at least one packed frame
        # each, since a POV-Ray process costs about as much CPU to start as a packed frame to trace,
        # but a short job is spread over the CPUs (a process traces on one) while each batch keeps
        # SPREAD_MIN_SUNS suns.
        spread = max(1, min(cfg.usable_cpus(), len(day) // cfg.SPREAD_MIN_SUNS))
        per = max(min(k, -(-len(day) // spread)), -(-len(day) // self.processes))
        per = max(1, min(n, -(-per // k) * k if per >= k else per))
        return night, [day[j : j + per] for j in range(0, len(day), per)]

    def render(
        self,
        indices: Iterable[int],
        *,
        on_result: Callable[[FrameResult], None] | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> list[FrameResult]:
        """Render frames ``indices`` of the plan, calling ``on_result`` as each ends.

        Raises
        ------
        StorageError
            When a file cannot be written (a full disk, say): no frame is
            reported done whose files are not all in place.
        RenderCanceled
            When the runner's ``cancel`` event was set: POV-Ray was killed, the
            remaining frames are not rendered.
        """
        try:
            return self._render(list(indices), on_result, should_stop)
        finally:
            for kind in self.kinds:
                kind.close()

    def _render(self, indices: list[int], on_result, should_stop) -> list[FrameResult]:
        reuse = self.reuse_map(indices)
        night, batches = self.batches([i for i in indices if i not in reuse])
        results: list[FrameResult] = []
        lock = threading.Lock()

        def report(rs: list[FrameResult]) -> None:
            with lock:
                results.extend(rs)
                if on_result:
                    for r in rs:
                        on_result(r)

        for i in night:
            report([self._night_frame(i)])

        def work(batch: list[int]) -> None:
            if should_stop and should_stop():
                return
            report(self.render_batch(batch))

        if batches:
            warm = [w for w in (kind.warm_up() for kind in self.kinds) if w is not None]
            with ThreadPoolExecutor(max_workers=min(self.processes, len(batches)) + len(warm)) as pool:
                for w in warm:
                    pool.submit(w)
                futures = [pool.submit(work, b) for b in batches]
                errors: list[Exception] = []
                for f in futures:
                    try:
                        f.result()
                    except (StorageError, RenderCanceled) as e:
                        # Let the other batches end first (a cancel ends them at once).
                        errors.append(e)
                if errors:
                    raise next((e for e in errors if isinstance(e, StorageError)), errors[0])
        if reuse and not (should_stop and should_stop()):
            self._reuse_frames(reuse, results, report)
        return sorted(results, key=lambda r: r.index)

    def _reuse_frames(self, reuse: dict[int, int], results: list[FrameResult],
                      report: Callable[[list[FrameResult]], None]) -> None:
        """Copy each reused frame's files from its rendered frame (rendering it when that one failed)."""
        done = {r.index: r for r in results if r.status is FrameStatus.done}
        for target, source in sorted(reuse.items()):
            src = done.get(source)
            if src is None:
                report(self.render_batch([target]))
                continue
            for kind in self._write_order:
                kind.reuse(source, target)
            report([replace(src, index=target, reused_from=source)])

    def reuse_map(self, indices: list[int]) -> dict[int, int]:
        """Frames that reuse an earlier rendered one: {frame: rendered frame}.

        Opt-in with ``output.reuse_tolerance_px``: decided from geometry alone,
        a daylight frame reuses the last rendered frame while no shadow tip
        (the ground shadow of an object's bounding-box corner) has moved by the
        tolerance in the image since it.
        """
        tol = self.request.output.reuse_tolerance_px
        if tol is None:
            return {}
        up = self.plan.sun_up
        day = sorted(i for i in indices if up[i])
        if len(day) < 2:
            return {}
        sun = self.plan.sun_direction_enu
        tips = np.stack([shadow_tip_pixels(self.job.scene.camera, self.job.bounds, sun[i], self.job.ground_z)
                         for i in day])
        key = reuse_keyframes(tips, tol)
        return {day[k]: day[int(key[k])] for k in range(len(day)) if key[k] != k}


FRAME_TABLE_COLUMNS = [
    "index",
    "time_utc",
    "time_local",
    "sun_azimuth_deg",
    "sun_elevation_deg",
    "sun_apparent_elevation_deg",
    "shadow_pixels",
    "status",
    "error",
    "magnetic_declination_deg",
    "sun_azimuth_scene_deg",
    "reused_from",
    "dni_w_m2",
    "dhi_w_m2",
    "ghi_w_m2",
    "footage_frame",
    "footage_time_utc",
]


def frame_table_rows(plan: FramePlan, results: dict[int, FrameResult]) -> list[dict]:
    rows = []
    for i in range(len(plan)):
        row = plan.row(i)
        r = results.get(i)
        row["shadow_pixels"] = r.shadow_pixels if r else 0
        row["status"] = (r.status if r else FrameStatus.pending).value
        row["error"] = r.error if r else ""
        row["reused_from"] = None if r is None else r.reused_from
        rows.append(row)
    return rows
