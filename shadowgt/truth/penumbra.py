"""Penumbra fractions: ``penumbra/000000.png``, 255 × the share of the solar disc a cast shadow hides.

With ``output.penumbra`` (exact method only) each frame also gets, at every
pixel, how much of the sun's disc is hidden from it: 0 fully lit, 255 umbra
(:func:`shadowgt.penumbra.penumbra_png_values`). The disc's angular radius
comes from the frame's Earth–Sun distance (:func:`shadowgt.penumbra.solar_disc_radius_deg`)
and it is sampled adaptively, each sample an exact-mask pass under a parallel
sun along it: a first pass on three circles (the rim and two inner ones,
:func:`shadowgt.penumbra.coarse_disc_offsets`), each frame's traced in a few
windows that cover its samples' shadow boxes, then a few more samples between
each pair of neighbouring samples of a circle that disagree somewhere, traced
only in windows round the pixels where they do (the penumbra band), each window
with only the intervals that disagree in it. Where one edge crosses the disc
the fraction is the area the hidden rim arc and the polyline through the
edge's crossings of the circles bound (:func:`shadowgt.penumbra.disc_fraction`);
the umbra (every first-pass sample hidden) and the lit set (none) are as
before. Passes are packed ``suns_per_frame`` a POV-Ray frame and spread over
processes of ``PENUMBRA_PACKED_FRAMES_PER_PROCESS`` packed frames each; one
more window is cut only where it saves what a process costs
(:data:`shadowgt.settings.PENUMBRA_PROCESS_COST_SUN_PX`). The windows change
no pixel: a sample is read only where it was traced. The binary mask stays the
disc centre's (the cast-shadow kind's).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from shadowgt.mask import encode_png
from shadowgt.request import Output
from shadowgt.passes import SunPasses, SunSet
from shadowgt.penumbra import (circle_refinement_offsets, coarse_disc_offsets, disc_directions, disc_fraction,
                               penumbra_png_values, refined_rim_states, solar_disc_radius_deg)
from shadowgt import settings as cfg
from shadowgt.region import PixelRegion, cover_rectangles
from shadowgt.store import FrameStore
from shadowgt.truth.base import FileOut, Frame, FrameFile, TruthKind

PENUMBRA_DIR = "penumbra"
"""Folder of the penumbra fractions, beside ``masks/`` (``output.penumbra``)."""
PENUMBRA_FILE = FrameFile(PENUMBRA_DIR, "penumbra.png", "penumbra_url", counts_to_quota=False)
"""``penumbra/000000.png``, served as ``penumbra.png`` (its bytes are not counted to the quota, as before)."""
PENUMBRA_PACKED_FRAMES_PER_PROCESS = 4
"""Most packed frames of disc samples a POV-Ray process renders (fewer where the batch's samples spread over the
renderer's processes fill them: :meth:`Penumbra._merged`)."""


def penumbra_path(store: FrameStore, index: int):
    """Where frame ``index``'s penumbra fractions live: ``penumbra/000000.png``."""
    return PENUMBRA_FILE.path(store, index)


class Penumbra(TruthKind):
    """The hidden share of the solar disc at every pixel of every frame (``output.penumbra``)."""

    name = "penumbra"
    files = (PENUMBRA_FILE,)
    asks_sun_passes = True

    def __init__(self, job, options=None):
        super().__init__(job, options)
        self._disc_radius: np.ndarray | None = None

    @classmethod
    def active(cls, output: Output) -> bool:
        return bool(output.penumbra)

    @property
    def disc_radius_deg(self) -> np.ndarray:
        """The solar disc's angular radius at each planned frame, degrees (from the Earth–Sun distance)."""
        if self._disc_radius is None:
            plan = self.job.plan
            base, first = getattr(plan, "plan", plan), getattr(plan, "first", 0)
            radius = np.zeros(first + len(base))
            radius[first:] = solar_disc_radius_deg(base.times_utc)
            self._disc_radius = radius
        return self._disc_radius

    def sun_passes(self, indices: list[int]) -> SunPasses:
        """The first pass of disc samples of each frame of ``indices`` that can see a cast shadow: a set a
        window, the windows a few rectangles that cover that frame's samples' shadow boxes
        (:func:`shadowgt.region.cover_rectangles`; without ``trace_only_shadow_region`` one set a frame)."""
        job = self.job
        _, offsets = coarse_disc_offsets(job.request.output.penumbra_samples)
        sun = job.plan.sun_direction_enu
        sets = []
        for i in indices:
            dirs = disc_directions(sun[i], float(self.disc_radius_deg[i]), offsets)
            labels = [(i, k) for k in range(len(dirs))]
            if not job.trace_only_shadow_region:
                sets.append(SunSet(dirs, labels, None, suns_per_process=self._per_process))
                continue
            cam = job.render_camera
            cover = np.zeros((cam.height_px, cam.width_px), dtype=bool)
            # One region for every sample at once (each caster's box round its volumes under all of them):
            # a 72nd of the cost of a region a sample, and it holds each sample's.
            boxes = job.shadow_boxes(dirs)
            for r0, r1, c0, c1 in () if boxes is None else boxes:
                cover[r0 : r1 + 1, c0 : c1 + 1] = True
            # A window is a POV-Ray process: cut one more only where it saves what a process costs.
            windows = cover_rectangles(cover, max_parts=job.max_windows,
                                       min_saving_px=-(-cfg.PENUMBRA_PROCESS_COST_SUN_PX // len(dirs)))
            sets += [SunSet(dirs, labels, w.scaled(job.canvas_scale), suns_per_process=self._per_process)
                     for w in windows]
        return SunPasses(self._merged(sets))

    @property
    def _per_process(self) -> int:
        # POV-Ray waits about a quarter of a second between animation frames whatever their work: the
        # samples go to several processes at once, each with a few packed frames.
        return self.job.suns_per_frame * PENUMBRA_PACKED_FRAMES_PER_PROCESS

    def _merged(self, sets: list[SunSet]) -> list[SunSet]:
        """``sets`` merged where that saves (:func:`merge_small_sets`), their suns spread over the renderer's
        processes: a stage's wall time is its longest process's packed frames, and POV-Ray mostly waits."""
        spf = self.job.suns_per_frame
        total = sum(len(s.suns_enu) for s in sets)
        per = min(self._per_process, spf * max(1, -(-total // (spf * max(1, self.job.processes)))))
        return [replace(s, suns_per_process=per) for s in merge_small_sets(sets, per)]

    def collect(self, indices, passes, masks) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Per frame, the hidden share of the solar disc at each canvas pixel, and how many first-pass samples
        are hidden there; each circle is refined first where its samples disagree (:meth:`_refine`)."""
        w, h = self.job.canvas_size
        circles, offsets = coarse_disc_offsets(self.job.request.output.penumbra_samples)
        ends = np.cumsum([0] + [m for _, m, _ in circles])
        out = {i: (np.zeros((h, w)), np.zeros((h, w), dtype=np.uint16)) for i in indices}
        first: dict[int, np.ndarray] = {}
        for s, hits in zip(passes.sets, masks):
            for (i, k), hit in zip(s.labels, hits):
                if i not in first:
                    first[i] = np.zeros((len(offsets), h, w), dtype=bool)
                # A frame's windows do not overlap: outside its own window a set reads as lit.
                first[i][k] |= hit
        added = self._refine(first, circles, ends)
        for i, hits in first.items():
            count = hits.sum(axis=0, dtype=np.uint16)
            band = (count > 0) & (count < len(offsets))
            frac = (count == len(offsets)).astype(float)
            if band.any():
                fines = [refined_rim_states(hits[a:b, band].T,
                                            {j: x[:, band].T for (c2, j), x in added.get(i, {}).items() if c2 == c}, refine)
                         for c, ((_, _, refine), a, b) in enumerate(zip(circles, ends, ends[1:]))]
                frac[band] = disc_fraction(fines, hits[ends[1]:, band].T, circles)
            out[i] = (frac, count)
        return out

    def _refine(self, first: dict[int, np.ndarray], circles, ends) -> dict[int, dict[tuple[int, int], np.ndarray]]:
        """The added samples of each frame: ``refine`` in each interval between neighbouring first-pass samples
        of a circle that disagree at some pixel, traced in a few windows that cover the pixels where some do,
        each window with the intervals that disagree in it; by frame, then (circle, interval), shape
        ``(refine, h, w)``."""
        job, sun, sets = self.job, self.job.plan.sun_direction_enu, []
        for i, hits in first.items():
            differ = {}
            for c, ((radius, m, refine), a, b) in enumerate(zip(circles, ends, ends[1:])):
                d = hits[a:b] != np.roll(hits[a:b], -1, axis=0)
                differ.update({(c, int(j)): d[j] for j in np.flatnonzero(d.any(axis=(1, 2)))})
            if not differ:
                continue
            suns = sum(circles[c][2] for c, _ in differ)
            windows = cover_rectangles(np.logical_or.reduce(list(differ.values())), max_parts=job.max_windows,
                                       min_saving_px=-(-cfg.PENUMBRA_PROCESS_COST_SUN_PX // suns))
            for w in windows:
                inside = [(c, j) for (c, j), d in differ.items() if d[w.row0 : w.row1 + 1, w.col0 : w.col1 + 1].any()]
                offsets = [circle_refinement_offsets(*circles[c], [j]) for c, j in inside]
                dirs = disc_directions(sun[i], float(self.disc_radius_deg[i]), np.concatenate(offsets))
                labels = [(i, c, j) for c, j in inside for _ in range(circles[c][2])]
                sets.append(SunSet(dirs, labels, w, suns_per_process=self._per_process))
        added: dict[int, dict[tuple[int, int], np.ndarray]] = {}
        if sets:
            sets = self._merged(sets)
            for s, hits in zip(sets, job.render_sun_passes(SunPasses(sets))):
                q = 0
                while q < len(hits):
                    i, c, j = s.labels[q]
                    refine = circles[c][2]
                    got = np.stack(hits[q : q + refine])
                    # The windows do not overlap: outside its own, a set reads as lit.
                    was = added.setdefault(i, {}).get((c, j))
                    added[i][(c, j)] = got if was is None else was | got
                    q += refine
        return added

    def finish(self, frame: Frame) -> list[FileOut]:
        fraction, samples = frame.extras[self.name]
        warp = self.job.warp
        if warp is not None:
            fraction, samples = warp.mask(fraction), warp.mask(samples)
        png = penumbra_png_values(fraction, samples, len(coarse_disc_offsets(self.job.request.output.penumbra_samples)[1]))
        return [(PENUMBRA_FILE, encode_png(png))]

    def night(self, index: int) -> list[FileOut]:
        cam = self.job.request.camera
        return [(PENUMBRA_FILE, encode_png(np.zeros((cam.height_px, cam.width_px), dtype=np.uint8)))]


def merge_small_sets(sets: list[SunSet], per_process: int) -> list[SunSet]:
    """``sets`` (one window each, of one frame or several) merged where one window around two traces fewer
    sun-pixels than the two plus the POV-Ray processes it saves (:data:`shadowgt.settings.PENUMBRA_PROCESS_COST_SUN_PX`).

    A small scene's frames then share processes and fill their packed frames (72 first-pass samples are one
    and a half packed frames alone); a large one keeps its windows. No pixel changes: a sample is read only
    where its own frame's window, or its interval's disagreement, put it, and beyond its frame's shadow boxes
    a first-pass sample is lit wherever it is traced.
    """
    def cost(region, suns: int) -> int:
        px = (region.row1 - region.row0 + 1) * (region.col1 - region.col0 + 1)
        return cfg.PENUMBRA_PROCESS_COST_SUN_PX * -(-suns // per_process) + suns * px

    out: list[SunSet] = []
    for s in sets:
        last = out[-1] if out else None
        if last is None or last.region is None or s.region is None:
            out.append(s)
            continue
        both = s.region.union(last.region)
        n, m = len(last.suns_enu), len(s.suns_enu)
        if cost(both, n + m) <= cost(last.region, n) + cost(s.region, m):
            out[-1] = SunSet(np.concatenate([last.suns_enu, s.suns_enu]), last.labels + s.labels, both,
                             suns_per_process=per_process)
        else:
            out.append(s)
    return out
