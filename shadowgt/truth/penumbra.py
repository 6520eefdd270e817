"""Penumbra fractions: ``penumbra/000000.png``, 255 × the share of the solar disc a cast shadow hides.

With ``output.penumbra`` (exact method only) each frame also gets, at every
pixel, how much of the sun's disc is hidden from it: 0 fully lit, 255 umbra
(:func:`shadowgt.penumbra.penumbra_png_values`). The disc's angular radius
comes from the frame's Earth–Sun distance (:func:`shadowgt.penumbra.solar_disc_radius_deg`)
and it is sampled at ``output.penumbra_samples`` directions
(:func:`shadowgt.penumbra.disc_sample_directions`): each sample is an exact-mask
pass under a parallel sun along it. A batch's samples are one set of sun
passes, traced only in the union of the samples' cast-shadow regions, packed
``suns_per_frame`` a POV-Ray frame and spread over processes of
``PENUMBRA_PACKED_FRAMES_PER_PROCESS`` packed frames each. The binary mask stays
the disc centre's (the cast-shadow kind's).
"""

from __future__ import annotations

import numpy as np

from shadowgt.mask import encode_png
from shadowgt.models import Output
from shadowgt.passes import SunPasses, SunSet
from shadowgt.penumbra import disc_sample_directions, disc_samples, penumbra_png_values, solar_disc_radius_deg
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
        """Every disc sample of the frames ``indices`` that can see a cast shadow, as one set."""
        job = self.job
        n = job.request.output.penumbra_samples
        sun = job.plan.sun_direction_enu
        dirs = {i: disc_sample_directions(sun[i], float(self.disc_radius_deg[i]), n) for i in indices}
        region = None
        todo = list(indices)
        if job.trace_only_shadow_region:
            todo = []
            for i in indices:
                rs = [r for r in (job.shadow_region(d) for d in dirs[i]) if r is not None]
                if rs:
                    todo.append(i)
                    for r in rs:
                        region = r.union(region)
            if region is not None:
                region = region.scaled(job.canvas_scale)
        if not todo:
            return SunPasses()
        labels = [(i, k) for i in todo for k in range(n)]
        # POV-Ray waits about a quarter of a second between animation frames whatever their work: the
        # samples go to several processes at once, each with a few packed frames.
        per = job.suns_per_frame * PENUMBRA_PACKED_FRAMES_PER_PROCESS
        return SunPasses([SunSet(np.array([dirs[i][k] for i, k in labels]), labels, region, suns_per_process=per)])

    def collect(self, indices, passes, masks) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Per frame, the share of the solar disc (weighted samples) that finds each canvas pixel in a cast
        shadow, and how many samples (rim ones too) do."""
        w, h = self.job.canvas_size
        _, weights = disc_samples(self.job.request.output.penumbra_samples)
        counts = {i: (np.zeros((h, w), dtype=np.float64), np.zeros((h, w), dtype=np.uint16)) for i in indices}
        # Summed in sample order, whatever order the processes end in: the same fractions every run.
        for s, hits in zip(passes.sets, masks):
            for (i, k), hit in zip(s.labels, hits):
                counts[i][0][hit] += weights[k]
                counts[i][1][hit] += 1
        return counts

    def finish(self, frame: Frame) -> list[FileOut]:
        fraction, samples = frame.extras[self.name]
        warp = self.job.warp
        if warp is not None:
            fraction, samples = warp.mask(fraction), warp.mask(samples)
        png = penumbra_png_values(fraction, samples, self.job.request.output.penumbra_samples)
        return [(PENUMBRA_FILE, encode_png(png))]

    def night(self, index: int) -> list[FileOut]:
        cam = self.job.request.camera
        return [(PENUMBRA_FILE, encode_png(np.zeros((cam.height_px, cam.width_px), dtype=np.uint8)))]
