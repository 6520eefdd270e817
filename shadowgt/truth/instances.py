"""Instance ids: ``objects/000000.png`` (what is seen) and ``shadows/000000.png`` (what casts the shadow).

With ``output.instances`` (exact method only) each frame also gets two 16-bit
grey PNGs of instance ids (:mod:`shadowgt.instances` gives the ids and the
method), and the job ``instances.csv`` (each id's object) and
``annotations.json`` (COCO/SOBA style) once its frames are done:

* ``objects/``: one static pass (:attr:`shadowgt.scene.Pass.objects`, the camera
  and scene do not move) rendered on first use and written to every frame;
* ``shadows/``: for each instance, one set of sun passes in which only it casts
  shadows (:attr:`shadowgt.scene.Pass.caster`), for the batch's frames whose
  region of its shadow is seen, traced only there; where several instances block
  a pixel of the frame's cast-shadow mask the nearest occluder takes it: the
  instance a ray from the pixel's point towards the sun meets first, one small
  :attr:`shadowgt.scene.Pass.occluder` render a frame over those pixels only,
  their points from one static :attr:`shadowgt.scene.Pass.depth` pass
  (:func:`shadowgt.instances.nearest_occluder`, :mod:`shadowgt.occluder`).
"""

from __future__ import annotations

import threading
from typing import Iterator

import numpy as np

from shadowgt import depth, occluder
from shadowgt import instances as inst
from shadowgt.request import JobRequest, Output
from shadowgt.passes import FramePass, SunPasses, SunSet
from shadowgt.region import disjoint_groups
from shadowgt.scene import Pass
from shadowgt.store import FRAME_FILE_FORMAT, FrameStore, atomic_write
from shadowgt.truth.base import FileOut, Frame, FrameFile, TruthKind

OBJECTS_FILE = FrameFile(inst.OBJECTS_DIR, "objects.png", counts_to_quota=False)
"""``objects/000000.png``, served as ``objects.png`` (not counted to the quota, as before)."""
SHADOWS_FILE = FrameFile(inst.SHADOWS_DIR, "shadows.png", counts_to_quota=False)
"""``shadows/000000.png``, served as ``shadows.png`` (not counted to the quota, as before)."""
CASTER_PROCESSES = 8
"""One-caster POV-Ray processes of a batch at once."""


def instance_path(store: FrameStore, folder: str, index: int):
    """Where frame ``index``'s id PNG lives: ``objects/000000.png`` or ``shadows/000000.png``."""
    if folder not in (inst.OBJECTS_DIR, inst.SHADOWS_DIR) or not isinstance(index, int) or index < 0:
        raise ValueError("not an instance file")
    return store.root / folder / FRAME_FILE_FORMAT.format(index)


def write_instance_files(store: FrameStore, request: JobRequest, plan, done: list[int]) -> None:
    """``instances.csv`` and ``annotations.json`` of a job whose frames ``done`` are rendered (``output.instances``)."""
    atomic_write(store.root / inst.INSTANCES_CSV, inst.instances_csv(request))
    frames = [(i, FRAME_FILE_FORMAT.format(i), plan.row(i)["time_utc"]) for i in sorted(done)]
    doc = inst.annotations_json(request, frames,
                                lambda i: inst.read_id_png(instance_path(store, inst.OBJECTS_DIR, i)),
                                lambda i: inst.read_id_png(instance_path(store, inst.SHADOWS_DIR, i)))
    atomic_write(store.root / inst.ANNOTATIONS_JSON, doc)


class Instances(TruthKind):
    """The visible and the shadow-casting instance of every pixel of every frame (``output.instances``)."""

    name = "instances"
    files = (OBJECTS_FILE, SHADOWS_FILE)
    job_files = (inst.ANNOTATIONS_JSON, inst.INSTANCES_CSV)
    asks_sun_passes = True

    def __init__(self, job, options=None):
        super().__init__(job, options)
        self._lock = threading.Lock()
        self._ids_lock = threading.Lock()
        self._depth_lock = threading.Lock()
        self._object_ids: np.ndarray | None = None
        self._instance_solids: list | None = None
        self._hulls: dict[int, np.ndarray] | None = None
        self._seen_points: np.ndarray | None = None

    @classmethod
    def active(cls, output: Output) -> bool:
        return bool(output.instances)

    def frame_passes(self) -> list[FramePass]:
        # The frame's cast-shadow mask (the cast-shadow kind's) bounds the shadow ids.
        return [FramePass(Pass.cast, crop=True)]

    def object_ids(self) -> np.ndarray:
        """The object seen at each pixel (1-based ids, 0 ground or sky), rendered once: the camera and scene are static."""
        # Rendered under the lock, like the deferred-shading buffers: batches finishing at once wait for
        # the one render instead of each starting its own.
        with self._ids_lock:
            if self._object_ids is None:
                [img] = self.job.render_static((Pass.objects,))
                ids = np.rint(img[..., 0].astype(np.float64) * 65535.0).astype(np.uint16)
                warp = self.job.warp
                self._object_ids = ids if warp is None else warp.mask(ids)
            return self._object_ids

    @property
    def instance_solids(self) -> list:
        """Each instance with its hull points and casters' bounds (:func:`shadowgt.instances.instance_solids`), once."""
        with self._lock:
            if self._instance_solids is None:
                self._instance_solids = inst.instance_solids(self.job.request)
            return self._instance_solids

    def sun_passes(self, indices: list[int]) -> SunPasses:
        """One set a group of instances whose shadow regions never meet in a frame: the frames ``indices``
        where a shadow of one of them can be seen, only they casting shadows, traced only in the union of
        their shadow regions over those frames (:func:`shadowgt.region.disjoint_groups`)."""
        # The static passes beside the caster passes, not after them: collect needs the depth pass where
        # shadows overlap, finish the object ids.
        if len(self.instance_solids) >= 2 and self._seen_points is None:
            threading.Thread(target=self._prefetch, args=(self.seen_points,), daemon=True).start()
        if self._object_ids is None:
            threading.Thread(target=self._prefetch, args=(self.object_ids,), daemon=True).start()
        return SunPasses(self._caster_sets(indices), parallel=CASTER_PROCESSES)

    @staticmethod
    def _prefetch(render) -> None:
        try:
            render()
        except Exception:  # noqa: BLE001 - only a head start: rendered again where needed, and raised there
            pass

    def _caster_sets(self, indices: list[int]) -> Iterator[SunSet]:
        # A generator: each group's processes start while the next group's set is made.
        job = self.job
        sun = job.plan.sun_direction_enu
        ids = range(1, len(self.instance_solids) + 1)
        if not job.trace_only_shadow_region:
            # No regions tell one instance's shadow from another's: a pass an instance, traced everywhere.
            for k in ids:
                yield SunSet(sun[indices], [(i, ((k, None),)) for i in indices], None, caster=(k,))
            return
        # Each instance's casters: a building feature's own polygons one by one (a box round the
        # whole block, or even round one feature's MultiPolygon, would trace far more).
        items = [casters for _, _, casters in self.instance_solids]
        regions = [list(r) for r in zip(*(job.shadow_regions(sun[i], items) for i in indices))]
        seen = [k for k in range(len(regions)) if any(r is not None for r in regions[k])]
        scale = job.canvas_scale
        for group in disjoint_groups([regions[k] for k in seen]):
            members = [seen[g] for g in group]
            labels, region = [], None
            for f, i in enumerate(indices):
                here = tuple((ids[k], regions[k][f].scaled(scale)) for k in members if regions[k][f] is not None)
                if here:
                    labels.append((i, here))
                    for _, r in here:
                        region = r.union(region)
            yield SunSet(sun[[i for i, _ in labels]], labels, region, caster=tuple(ids[k] for k in members))

    def collect(self, indices, passes, masks) -> dict[int, tuple[dict[int, np.ndarray], np.ndarray | None]]:
        """Per frame: where each instance alone casts a shadow (instance → canvas pixels), and where those
        overlap the nearest occluder's id (:meth:`occluder_hits`)."""
        out: dict[int, dict[int, np.ndarray]] = {i: {} for i in indices}
        for s, hits in zip(passes.sets, masks):
            for (i, here), hit in zip(s.labels, hits):
                if len(s.caster) == 1:
                    [(k, _)] = here
                    out[i][k] = hit
                    continue
                # Several cast in this pass, their regions of frame i apart: within an instance's own
                # region every shadow the pass holds is its own (its shadow lies nowhere else).
                for k, region in here:
                    out[i][k] = hit & region.mask(*hit.shape)
        nearest = self.occluder_hits(out)
        return {i: (out[i], nearest[i]) for i in indices}

    def seen_points(self) -> np.ndarray:
        """The point each canvas pixel sees (POV-Ray units, NaN: sky), from one depth pass of the job."""
        with self._depth_lock:
            if self._seen_points is None:
                [img] = self.job.render_static((Pass.depth,), cache=True)
                raw = np.rint(img.astype(np.float64) * 65535.0)
                self._seen_points = depth.seen_points_pov(self.job.scene, raw)
            return self._seen_points

    def occluder_hits(self, blocked: dict[int, dict[int, np.ndarray]]) -> dict[int, np.ndarray | None]:
        """Per frame, where two or more instances block a pixel, the one a ray from it towards the sun meets
        first (:func:`shadowgt.occluder.nearest_hits`), 0 elsewhere; None where no shadows overlap.
        ``blocked`` is :meth:`collect`'s, frame → instance → pixels; all frames share one render."""
        sun = self.job.plan.sun_direction_enu
        where, suns, points = {}, [], []
        for i, b in blocked.items():
            both = sum(m.astype(np.uint16) for m in b.values()) >= 2 if len(b) >= 2 else None
            if both is None or not both.any():
                continue
            pts = self.seen_points()[both]
            ok = np.isfinite(pts).all(axis=1)
            rows, cols = np.nonzero(both)
            where[i] = (both.shape, rows[ok], cols[ok])
            points.append(pts[ok])
            suns.append(np.broadcast_to(sun[i], pts[ok].shape))
        out: dict[int, np.ndarray | None] = {i: None for i in blocked}
        if not where:
            return out
        ids = occluder.nearest_hits(self.job.runner, self.job.scene, np.vstack(suns), np.vstack(points))
        a = 0
        for i, (shape, rows, cols) in where.items():
            hits = np.zeros(shape, np.uint16)
            hits[rows, cols] = ids[a : a + len(rows)]
            a += len(rows)
            out[i] = hits
        return out

    def finish(self, frame: Frame) -> list[FileOut]:
        if self._hulls is None:
            self._hulls = {i.id: hull for i, hull, _ in self.instance_solids}
        blocked, hits = frame.extras[self.name]
        shadows = inst.nearest_occluder(blocked, self._hulls, self.job.plan.sun_direction_enu[frame.index],
                                        frame.cast_shadow, hits=hits)
        warp = self.job.warp
        if warp is not None:
            shadows = warp.mask(shadows)
        return [(OBJECTS_FILE, inst.encode_id_png(self.object_ids())), (SHADOWS_FILE, inst.encode_id_png(shadows))]

    def night(self, index: int) -> list[FileOut]:
        cam = self.job.request.camera
        empty = np.zeros((cam.height_px, cam.width_px), dtype=np.uint8)
        return [(OBJECTS_FILE, inst.encode_id_png(self.object_ids())), (SHADOWS_FILE, inst.encode_id_png(empty))]

    @classmethod
    def write_job_files(cls, store: FrameStore, request: JobRequest, plan, done: list[int]) -> None:
        write_instance_files(store, request, plan, done)
