"""Penumbra fractions: ``penumbra/000000.png``, 255 × the share of the solar disc a cast shadow hides.

With ``output.penumbra`` (exact method only) each frame also gets, at every
pixel, how much of the sun's disc is hidden from it: 0 fully lit, 255 umbra
(:func:`shadowgt.penumbra.penumbra_png_values`). The disc's angular radius
comes from the frame's Earth–Sun distance (:func:`shadowgt.penumbra.solar_disc_radius_deg`)
and it is sampled adaptively, each sample an exact-mask pass under a parallel
sun along it: a first pass of ``output.penumbra_samples // 3`` rim and ``// 6``
area samples (:func:`shadowgt.penumbra.coarse_disc_offsets`), each frame's
traced in its own cast-shadow region, then ``RIM_REFINE`` more rim samples
between each pair of neighbouring rim samples that disagree somewhere, traced
only in the window around the pixels where they do (the penumbra band). The
fraction is the area the hidden rim arcs and their chords bound
(:func:`shadowgt.penumbra.rim_hull_fraction`); the umbra (every first-pass
sample hidden) and the lit set (none) are as before. Passes are packed
``suns_per_frame`` a POV-Ray frame and spread over processes of
``PENUMBRA_PACKED_FRAMES_PER_PROCESS`` packed frames each. The binary mask stays
the disc centre's (the cast-shadow kind's).
"""

from __future__ import annotations

import numpy as np

from shadowgt.mask import encode_png
from shadowgt.request import Output
from shadowgt.passes import SunPasses, SunSet
from shadowgt.penumbra import (RIM_PHASE, RIM_REFINE, coarse_disc_offsets, disc_directions, penumbra_png_values,
                               refined_rim_states, rim_hull_fraction, rim_refinement_offsets, solar_disc_radius_deg)
from shadowgt.region import PixelRegion
from shadowgt.store import FrameStore
from shadowgt.truth.base import FileOut, Frame, FrameFile, TruthKind

PENUMBRA_DIR = "penumbra"
"""Folder of the penumbra fractions, beside ``masks/`` (``output.penumbra``)."""
PENUMBRA_FILE = FrameFile(PENUMBRA_DIR, "penumbra.png", "penumbra_url", counts_to_quota=False)
"""``penumbra/000000.png``, served as ``penumbra.png`` (its bytes are not counted to the quota, as before)."""
PENUMBRA_PACKED_FRAMES_PER_PROCESS = 4
"""Packed frames of disc samples a POV-Ray process renders (96 samples a frame are 6 packed frames)."""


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
        frame, traced in the union of that frame's samples' shadow regions."""
        job = self.job
        _, offsets, _ = coarse_disc_offsets(job.request.output.penumbra_samples)
        sun = job.plan.sun_direction_enu
        sets = []
        for i in indices:
            dirs = disc_directions(sun[i], float(self.disc_radius_deg[i]), offsets)
            region = None
            if job.trace_only_shadow_region:
                rs = [r for r in (job.shadow_region(d) for d in dirs) if r is not None]
                if not rs:
                    continue
                for r in rs:
                    region = r.union(region)
                region = region.scaled(job.canvas_scale)
            sets.append(SunSet(dirs, [(i, k) for k in range(len(dirs))], region, suns_per_process=self._per_process))
        return SunPasses(sets)

    @property
    def _per_process(self) -> int:
        # POV-Ray waits about a quarter of a second between animation frames whatever their work: the
        # samples go to several processes at once, each with a few packed frames.
        return self.job.suns_per_frame * PENUMBRA_PACKED_FRAMES_PER_PROCESS

    def collect(self, indices, passes, masks) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Per frame, the hidden share of the solar disc at each canvas pixel, and how many first-pass samples
        are hidden there; the rim is refined first where its samples disagree (:meth:`_refine`)."""
        w, h = self.job.canvas_size
        n = self.job.request.output.penumbra_samples
        rim, offsets, weights = coarse_disc_offsets(n)
        out = {i: (np.zeros((h, w)), np.zeros((h, w), dtype=np.uint16)) for i in indices}
        first = {s.labels[0][0]: np.stack(hits) for s, hits in zip(passes.sets, masks)}
        added = self._refine(first, rim)
        for i, hits in first.items():
            count = hits.sum(axis=0, dtype=np.uint16)
            band = (count > 0) & (count < len(offsets))
            frac = (count == len(offsets)).astype(float)
            if band.any():
                fine = refined_rim_states(hits[:rim, band].T, {j: a[:, band].T for j, a in added.get(i, {}).items()})
                frac[band] = rim_hull_fraction(fine, hits[rim:, band].T, offsets[rim:], weights,
                                               2 * np.pi * RIM_PHASE / rim)
            out[i] = (frac, count)
        return out

    def _refine(self, first: dict[int, np.ndarray], rim: int) -> dict[int, dict[int, np.ndarray]]:
        """The added rim samples of each frame: ``RIM_REFINE`` in each interval between first-pass rim samples
        that disagree at some pixel, traced in the box around the pixels where some do; by frame, then
        interval, shape ``(RIM_REFINE, h, w)``."""
        job, sun, sets = self.job, self.job.plan.sun_direction_enu, []
        for i, hits in first.items():
            differ = hits[:rim] != np.roll(hits[:rim], -1, axis=0)
            intervals = np.flatnonzero(differ.any(axis=(1, 2)))
            if not len(intervals):
                continue
            rows, cols = np.nonzero(differ.any(axis=0))
            region = PixelRegion(int(rows.min()), int(rows.max()), int(cols.min()), int(cols.max()))
            dirs = disc_directions(sun[i], float(self.disc_radius_deg[i]), rim_refinement_offsets(rim, intervals))
            labels = [(i, int(j)) for j in intervals for _ in range(RIM_REFINE)]
            sets.append(SunSet(dirs, labels, region, suns_per_process=self._per_process))
        added: dict[int, dict[int, np.ndarray]] = {}
        if sets:
            for s, hits in zip(sets, job.render_sun_passes(SunPasses(sets))):
                for q in range(0, len(hits), RIM_REFINE):
                    i, j = s.labels[q]
                    added.setdefault(i, {})[j] = np.stack(hits[q : q + RIM_REFINE])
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
