"""POV-Ray passes of a job: what the kinds of truth ask for, and how it is rendered.

A kind of truth (:mod:`shadowgt.truth`) asks for three sorts of passes; this
module renders them, knowing no kind by name:

* **Frame passes** (:class:`FramePass`): one pass a frame of the batch, under
  the frame's own sun (the exact mask, the image, the shadowless image). The
  passes every active kind asks for are merged (:func:`merge_frame_passes`): a
  pass is traced only where a cast shadow can fall when every kind asking for it
  allows that, passes rendered the same way share a POV-Ray process, a way that
  holds only exact-mask passes packs several suns a POV-Ray frame
  (:func:`render_mask_passes`), and a cropped way is traced in a few windows
  (:func:`shadowgt.region.cover_rectangles`), each through a camera narrowed to
  it (:func:`window_scene`), all at once.
* **Sun passes** (:class:`SunSet`): exact-mask passes under suns of the kind's
  choosing (the solar disc's samples) or with one instance alone casting
  shadows, in a region the kind gives, packed, spread over processes.
* **Static passes**: the sun does not move them (normals, albedo, object ids):
  rendered once a sequence over the whole canvas, optionally kept in the job's
  ``cache/`` so every chunk of the job reads them (:meth:`RenderJob.render_static`).

Everything is rendered on the *canvas*: the request's pinhole, or, with
``output.distortion: "apply"``, a padded undistorted one sampled
``CANVAS_SUPERSAMPLE`` times a pixel side that the kinds resample into the
distorted frame (:attr:`RenderJob.warp`).
"""

from __future__ import annotations

import hashlib
import io
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Iterable

import numpy as np

from shadowgt import settings as cfg
from shadowgt.camera import CameraFrame, camera_frame
from shadowgt.daylight import sequence_exposure
from shadowgt.distortion import DistortionWarp, build_warp
from shadowgt.errors import PovrayOutputInvalid, StorageError
from shadowgt.mask import exact_cast_shadow_mask, unpack_cast_shadow_bits, unpack_exact_mask_passes
from shadowgt.request import DistortionOutput, JobRequest, LightingModel
from shadowgt.plan import FramePlan
from shadowgt.povray import PovrayRunner
from shadowgt.region import PixelRegion, cast_shadow_region, cast_shadow_regions, cover_rectangles
from shadowgt.scene import Pass, PreparedScene, batch_scene_text, prepare_scene, shadow_casters, shadow_casters_convex
from shadowgt.store import FrameStore, atomic_write

CANVAS_SUPERSAMPLE = 2
"""With ``output.distortion: "apply"`` the undistorted canvas is rendered at this many samples a pixel
side: the masks' nearest-neighbour resampling then moves an edge by at most ¼ pixel instead of ½, and
the images' bilinear resampling keeps chessboard corners as sharp as in an undistorted render."""
GBUFFER_CACHE_DIR = "cache"
"""Folder of a job's store where cached static passes (the deferred-shading buffers) are kept, so that
every chunk of the job reads them instead of rendering them again (not part of the archive, which lists
its members)."""
GBUFFER_CACHE_MAX_PIXELS = 4096 * 3072
"""Static passes of canvases larger than this are rendered again by each chunk rather than stored."""


@dataclass(frozen=True)
class FramePass:
    """One pass a frame of the batch, under the frame's own sun, that a kind of truth needs.

    Attributes
    ----------
    kind : Pass
        :attr:`Pass.cast` (the cast-shadow mask alone, bool), :attr:`Pass.mask` (the exact-mask pass),
        :attr:`Pass.image` or :attr:`Pass.shadowless`.
    crop : bool
        Only its pixels where a cast shadow can fall matter: it may be traced in the batch's
        cast-shadow region alone (and not at all in a frame where no cast shadow can be seen; every
        pixel outside reads 0).
    antialias : bool
        Render it anti-aliased (never windowed, never packed).
    supersample : int
        Sub-samples a canvas pixel side, odd (1: one ray a pixel). The pass is rendered on a canvas this
        many times finer (packed and windowed as at 1) and reaches the kind in ``Frame.supersampled``;
        ``Frame.passes`` holds its centre sub-samples, which are exactly the rays of a 1× render (a kind
        asking for it at 1 gets those: the exact mask stays exact at pixel centres).
    """

    kind: Pass
    crop: bool
    antialias: bool = False
    supersample: int = 1


@dataclass(frozen=True)
class SunSet:
    """Exact-mask passes under suns of a kind's choosing: one POV-Ray process (or several) traces them.

    Attributes
    ----------
    suns_enu : ndarray, shape (n, 3)
        Unit vectors towards each sun (ENU).
    labels : list
        One label a sun, handed back with its mask (a frame index, a (frame, sample) pair).
    region : PixelRegion or None
        Canvas pixels to trace (already at the canvas scale); None traces every pixel.
    caster : int, tuple of int or None
        Only this instance (1-based id, :mod:`shadowgt.instances`), or these, cast shadows.
    suns_per_process : int or None
        Spread the suns over processes of this many each, run at once; None: one process.
    """

    suns_enu: np.ndarray
    labels: list
    region: PixelRegion | None = None
    caster: int | tuple[int, ...] | None = None
    suns_per_process: int | None = None


@dataclass
class SunPasses:
    """A kind's sun passes for a batch: sets rendered with at most ``parallel`` POV-Ray processes at once
    (None: the renderer's ``processes``). ``sets`` may be a generator: each set starts rendering as it
    is made (:meth:`RenderJob.render_sun_passes`)."""

    sets: Iterable[SunSet] = field(default_factory=list)
    parallel: int | None = None


Way = tuple[bool, bool, int]
"""How a group of frame passes is rendered: (cropped to the shadow region, anti-aliased, scale: the canvas
scale times the sub-samples a canvas pixel side)."""


def merge_frame_passes(needs: list[FramePass], *, region_ok: bool, scale: int) -> dict[Way, list[Pass]]:
    """The frame passes the kinds ask for, each once, grouped by how they are rendered.

    A pass is cropped when ``region_ok`` and every kind asking for it allows it, anti-aliased when any
    asks for that, supersampled as finely as any asks (every ask 1 or that one odd value: the centre
    sub-samples serve the asks at 1); the passes of a group share a POV-Ray process (in the order first
    asked for). The exact-mask pass holds the cast-shadow mask: when both are asked for, :attr:`Pass.cast`
    follows :attr:`Pass.mask` in its group, rendered the way both allow, and is read from it
    (:func:`rendered_passes`).
    """
    ways: dict[Pass, list] = {}
    for n in needs:
        if n.supersample < 1 or n.supersample % 2 == 0:
            raise ValueError(f"supersample must be odd and positive, not {n.supersample}")
        crop, aa, ss = ways.setdefault(n.kind, [True, False, 1])
        if n.supersample > 1 and ss > 1 and n.supersample != ss:
            raise ValueError(f"{n.kind.name} asked for at {ss} and {n.supersample} sub-samples a side")
        ways[n.kind] = [crop and n.crop, aa or n.antialias, max(ss, n.supersample)]
    derived = Pass.cast in ways and Pass.mask in ways
    if derived:
        (crop_c, aa_c, ss_c), (crop_m, aa_m, ss_m) = ways.pop(Pass.cast), ways[Pass.mask]
        if ss_c > 1:
            # Read from the exact-mask pass at canvas resolution only: a kind wanting sub-samples reads
            # them from the supersampled exact-mask pass (shadowgt.truth.images).
            raise ValueError("the cast shadows are read from the exact-mask pass at 1 sub-sample a pixel")
        ways[Pass.mask] = [crop_c and crop_m, aa_c or aa_m, max(ss_c, ss_m)]
    groups: dict[Way, list[Pass]] = {}
    for p, (crop, aa, ss) in ways.items():
        group = groups.setdefault((region_ok and crop, aa, scale * ss), [])
        group.append(p)
        if derived and p is Pass.mask:
            group.append(Pass.cast)
    return groups


def rendered_passes(group: list[Pass]) -> list[Pass]:
    """The passes of a group POV-Ray renders: all but a :attr:`Pass.cast` read from the group's :attr:`Pass.mask`."""
    return [p for p in group if not (p is Pass.cast and Pass.mask in group)]


def window_scene(scene: PreparedScene, region: PixelRegion, width_px: int, height_px: int) -> PreparedScene:
    """``scene`` seen through only ``region`` of its ``width_px`` × ``height_px`` image: render it at the
    region's size and pixel ``(r, c)`` of that image is pixel ``(row0 + r, col0 + c)`` of the whole.

    POV-Ray shoots ``direction + s·right + t·up`` with ``s = (c + ½)/W − ½``, ``t = ½ − (r + ½)/H``
    (``CameraFrame.povray_vectors``); over a window of ``W'`` columns from ``col0`` the same rays are
    ``s = (col0/W + W'/2W − ½) + (W'/W)·s'``, so ``right`` shrinks by ``W'/W`` and ``direction`` moves by
    the window's centre (rows alike). The rays agree to rounding (about 1e-16 relative).
    """
    c = scene.camera_slots
    d = np.array([c["dir_x"], c["dir_y"], c["dir_z"]], dtype=float)
    r = np.array([c["right_x"], c["right_y"], c["right_z"]], dtype=float)
    u = np.array([c["up_x"], c["up_y"], c["up_z"]], dtype=float)
    cols, rows = region.col1 - region.col0 + 1, region.row1 - region.row0 + 1
    ds = region.col0 / width_px + cols / (2.0 * width_px) - 0.5
    dt = 0.5 - region.row0 / height_px - rows / (2.0 * height_px)
    d2, r2, u2 = d + ds * r + dt * u, r * (cols / width_px), u * (rows / height_px)
    slots = dict(c)
    slots.update(dir_x=d2[0], dir_y=d2[1], dir_z=d2[2], right_x=r2[0], right_y=r2[1], right_z=r2[2],
                 up_x=u2[0], up_y=u2[1], up_z=u2[2])
    return replace(scene, camera_slots=slots)


def render_mask_passes(runner: PovrayRunner, scene: PreparedScene, sun_dirs_enu: np.ndarray, width_px: int,
                       height_px: int, *, region: PixelRegion | None = None,
                       caster: int | tuple[int, ...] | None = None,
                       suns_per_frame: int = cfg.MASK_SUNS_PER_POVRAY_FRAME) -> list[np.ndarray]:
    """Exact-mask passes of the scene under each sun, packed ``suns_per_frame`` suns to a POV-Ray frame.

    Parameters
    ----------
    sun_dirs_enu : ndarray, shape (n, 3)
        Unit vectors towards each sun (ENU).
    region : PixelRegion, optional
        Trace only these pixels (the rest reads as nothing hit).
    caster : int or tuple of int, optional
        Only this instance (1-based id), or these, cast shadows (:attr:`Pass.caster`).
    suns_per_frame : int
        1 renders a frame a sun (:attr:`Pass.mask`); up to 16 packs that many suns into one frame
        (:attr:`Pass.mask_packed`, 8-bit output up to 8 suns, else 16-bit), which traces each
        camera ray once for all of them.

    Returns
    -------
    list of ndarray
        One uint8 array a sun, shape ``(height_px, width_px, 3)``, every channel 0 or 1: red lit by
        the sun, green facing it, blue any surface.
    """
    sun = np.asarray(sun_dirs_enu, dtype=float).reshape(-1, 3)
    n = len(sun)
    k = max(1, min(int(suns_per_frame), 16, n))
    common = dict(antialias=False, region=region, extra_files=scene.files, raw=True)
    if k == 1:
        text = batch_scene_text(scene, sun, [Pass.mask if caster is None else Pass.caster] * n,
                                None if caster is None else [caster] * n)
        return [img // 255 for img in runner.render_batch(text, n, width_px, height_px, bits=8, **common)]
    bits = 8 if k <= 8 else 16
    groups = [sun[j : j + k] for j in range(0, n, k)]
    text = batch_scene_text(scene, np.array([g[0] for g in groups]),
                            [Pass.mask_packed if caster is None else Pass.caster_packed] * len(groups),
                            None if caster is None else [caster] * len(groups), packed_suns=groups, packed_bits=bits)
    out: list[np.ndarray] = []
    for g, img in zip(groups, runner.render_batch(text, len(groups), width_px, height_px, bits=bits, **common)):
        try:
            out.extend(unpack_exact_mask_passes(img, len(g)))
        except ValueError as e:
            raise PovrayOutputInvalid(f"packed mask frame: {e}") from None
    return out


def render_cast_shadows(runner: PovrayRunner, scene: PreparedScene, sun_dirs_enu: np.ndarray, width_px: int,
                        height_px: int, *, region: PixelRegion | None = None,
                        caster: int | tuple[int, ...] | None = None,
                        suns_per_frame: int = cfg.MASK_SUNS_PER_POVRAY_FRAME) -> list[np.ndarray]:
    """The cast-shadow mask of the scene under each sun, packed up to ``suns_per_frame`` suns to a POV-Ray frame.

    The same masks as :func:`exact_cast_shadow_mask` of :func:`render_mask_passes`' passes, pixel for
    pixel, but with nothing else of the pass: each sun needs one bit, not two, so a frame holds three
    channels of suns (:attr:`Pass.cast`, :func:`shadowgt.mask.unpack_cast_shadow_bits`).

    Parameters
    ----------
    sun_dirs_enu : ndarray, shape (n, 3)
        Unit vectors towards each sun (ENU).
    region : PixelRegion, optional
        Trace only these pixels (the rest reads as no cast shadow).
    caster : int or tuple of int, optional
        Only this instance (1-based id), or these, cast shadows.
    suns_per_frame : int
        1 renders a frame a sun (:attr:`Pass.mask`); up to 48 packs that many suns into one frame
        (8-bit output up to 24 suns, else 16-bit).

    Returns
    -------
    list of ndarray
        One bool array a sun, shape ``(height_px, width_px)``: True in a cast shadow.
    """
    sun = np.asarray(sun_dirs_enu, dtype=float).reshape(-1, 3)
    n = len(sun)
    k = max(1, min(int(suns_per_frame), 3 * 16, n))
    if k == 1:
        return [exact_cast_shadow_mask(p) for p in render_mask_passes(runner, scene, sun, width_px, height_px,
                                                                      region=region, caster=caster, suns_per_frame=1)]
    bits = 8 if k <= 3 * 8 else 16
    groups = [sun[j : j + k] for j in range(0, n, k)]
    text = batch_scene_text(scene, np.array([g[0] for g in groups]),
                            [Pass.cast if caster is None else Pass.caster_cast] * len(groups),
                            None if caster is None else [caster] * len(groups), packed_suns=groups, packed_bits=bits)
    out: list[np.ndarray] = []
    images = runner.render_batch(text, len(groups), width_px, height_px, bits=bits, antialias=False, region=region,
                                 extra_files=scene.files, raw=True)
    for g, img in zip(groups, images):
        try:
            out.extend(unpack_cast_shadow_bits(img, len(g)))
        except ValueError as e:
            raise PovrayOutputInvalid(f"packed cast-shadow frame: {e}") from None
    return out


def _read_static_cache(path, shape: tuple[int, ...]) -> list[np.ndarray] | None:
    """The cached static renders (16-bit values as POV-Ray wrote them), or None when absent or unusable."""
    try:
        raw = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError):
        return None
    if raw.shape != shape or raw.dtype != np.uint16:
        return None
    return [raw[k].astype(np.float32) * np.float32(1.0 / 65535.0) for k in range(shape[0])]


def _write_static_cache(path, passes: list[np.ndarray]) -> None:
    if passes[0].shape[0] * passes[0].shape[1] > GBUFFER_CACHE_MAX_PIXELS:
        return
    raw = np.rint(np.stack(passes) * 65535.0).astype(np.uint16)  # exactly POV-Ray's 16-bit values
    buf = io.BytesIO()
    np.save(buf, raw, allow_pickle=False)
    try:
        atomic_write(path, buf.getvalue())
    except StorageError:
        pass  # only a cache: the next chunk renders the passes itself


class RenderJob:
    """One job's rendering: its scene on the canvas, its lighting, and the passes it runs.

    What a kind of truth sees of the renderer (:class:`shadowgt.truth.base.TruthKind`): the request, plan
    and store, the prepared scene, the warp into a distorted frame, and the three ways to render
    passes. The knobs are :class:`shadowgt.pipeline.FrameRenderer`'s.
    """

    def __init__(self, request: JobRequest, plan: FramePlan, store: FrameStore, runner: PovrayRunner, *,
                 processes: int, trace_only_shadow_region: bool = True, exposure: float | None = None,
                 region_as_window: bool = True, max_windows: int = cfg.REGION_MAX_WINDOWS,
                 convex_region: bool = True, suns_per_frame: int = cfg.MASK_SUNS_PER_POVRAY_FRAME):
        self.request, self.plan, self.store, self.runner = request, plan, store, runner
        self.processes = processes
        self.trace_only_shadow_region = trace_only_shadow_region
        self.exposure = exposure
        self.region_as_window = region_as_window
        self.max_windows = max(1, int(max_windows))
        self.convex_region = convex_region
        self.suns_per_frame = max(1, min(cfg.MAX_SUNS_PER_POVRAY_FRAME, int(suns_per_frame)))
        self.ground_z = request.scene.ground.z_m
        # Each caster's (transformed) bounds: meshes as placed, each building, the terrain.
        self.bounds = shadow_casters(request)
        self._convex = shadow_casters_convex(request)
        self._scene: PreparedScene | None = None
        self._scene_lock = threading.Lock()
        self._warp: DistortionWarp | None = None
        self._warp_built = False
        self._lighting: tuple[np.ndarray, np.ndarray] | None = None

    # -- the canvas --------------------------------------------------------

    @property
    def warp(self) -> DistortionWarp | None:
        """The resampling into the distorted frame (``output.distortion: "apply"``), else None."""
        with self._scene_lock:
            return self._warp_locked()

    def _warp_locked(self) -> DistortionWarp | None:
        if not self._warp_built:
            cam = self.request.camera
            if (self.request.output.distortion is DistortionOutput.apply and cam.distortion is not None
                    and not cam.distortion.is_zero):
                self._warp = build_warp(camera_frame(cam), cam.distortion)
            self._warp_built = True
        return self._warp

    @property
    def canvas_scale(self) -> int:
        """Samples a canvas pixel side: ``CANVAS_SUPERSAMPLE`` when renders are resampled into a distorted frame."""
        return CANVAS_SUPERSAMPLE if self.warp is not None else 1

    @property
    def render_camera(self) -> CameraFrame:
        """The pinhole POV-Ray renders: the request's, or the padded undistorted canvas of the warp."""
        return self.scene.camera

    @property
    def canvas_size(self) -> tuple[int, int]:
        """(width, height) of the rendered canvas, pixels."""
        cam, scale = self.render_camera, self.canvas_scale
        return cam.width_px * scale, cam.height_px * scale

    @property
    def scene(self) -> PreparedScene:
        with self._scene_lock:
            if self._scene is None:
                warp = self._warp_locked()
                self._scene = prepare_scene(self.request, warp.render_camera if warp is not None else None)
            return self._scene

    @property
    def lighting(self) -> tuple[np.ndarray, np.ndarray]:
        """Each frame's sun intensity and sky ambient in the images (``scene.lighting``; :mod:`shadowgt.daylight`)."""
        if self._lighting is None:
            n = len(self.plan)
            # A chunk's plan is a slice (shadowgt.timeline.PlanSlice): arrays indexed by the job's frame index.
            base, first = getattr(self.plan, "plan", self.plan), getattr(self.plan, "first", 0)
            if self.request.scene.lighting.model is LightingModel.clear_sky and base.irradiance is not None:
                irr = base.irradiance
                dni, dhi = np.zeros(n), np.zeros(n)
                dni[first:] = irr["dni_w_m2"].to_numpy()
                dhi[first:] = irr["dhi_w_m2"].to_numpy()
                k = self.exposure
                if k is None:
                    k = sequence_exposure(dni[first:], dhi[first:], base.sun_apparent_elevation_deg)
                self._lighting = (k * dni, k * dhi)
            else:
                self._lighting = (np.full(n, cfg.SUN_INTENSITY), np.full(n, cfg.SKY_AMBIENT))
        return self._lighting

    # -- where a cast shadow can fall ------------------------------------------

    @property
    def region_convex(self) -> list[bool] | None:
        """Which casters :func:`shadowgt.region.cast_shadow_region` may treat as convex (None: none)."""
        return self._convex if self.convex_region else None

    def shadow_region(self, sun_enu: np.ndarray, casters=None) -> PixelRegion | None:
        """The part of the render camera's image (before the canvas scale) that can hold a cast shadow
        under ``sun_enu``: of every caster (convex ones as such), or of ``casters`` (bounds) alone."""
        if casters is None:
            return cast_shadow_region(self.scene.camera, self.bounds, sun_enu, self.ground_z, self.region_convex)
        return cast_shadow_region(self.scene.camera, casters, sun_enu, self.ground_z)

    def shadow_regions(self, sun_enu: np.ndarray,
                       items: list[list[tuple[np.ndarray, np.ndarray]]]) -> list[PixelRegion | None]:
        """:meth:`shadow_region` of each item's casters (bounds), all at once
        (:func:`shadowgt.region.cast_shadow_regions`)."""
        return cast_shadow_regions(self.scene.camera, items, sun_enu, self.ground_z)

    def _shadow_parts(self, index: int) -> np.ndarray | None:
        """The boxes (rows and columns, inclusive) whose union holds frame ``index``'s cast shadows."""
        return self.shadow_boxes(self.plan.sun_direction_enu[index])

    def shadow_boxes(self, sun_enu: np.ndarray) -> np.ndarray | None:
        """The boxes (rows and columns, inclusive, of the render camera's image) whose union holds every cast
        shadow under ``sun_enu`` (or under each of several suns, shape ``(S, 3)``), shape ``(M, 4)``; None when
        none can be seen (:meth:`shadow_region`'s box)."""
        return cast_shadow_region(self.scene.camera, self.bounds, sun_enu, self.ground_z, self.region_convex,
                                  boxes_only=True)

    def _windows(self, indices: list[int], parts: dict[int, np.ndarray | None], scale: int) -> list[PixelRegion]:
        """Rectangles of the ``scale``× canvas that cover every frame's shadow boxes, each traced as a window
        of its own (:func:`shadowgt.region.cover_rectangles`)."""
        cam = self.render_camera
        cover = np.zeros((cam.height_px * scale, cam.width_px * scale), dtype=bool)
        for i in indices:
            for r0, r1, c0, c1 in parts[i]:
                cover[r0 * scale : (r1 + 1) * scale, c0 * scale : (c1 + 1) * scale] = True
        # A cut pays when the pixels it saves, over every frame, outweigh one more POV-Ray process.
        return cover_rectangles(cover, max_parts=self.max_windows,
                                min_saving_px=-(-cfg.WINDOW_COST_PX // max(1, len(indices))))

    # -- frame passes -------------------------------------------------------

    def frame_pass_jobs(self, indices: list[int], groups: dict[Way, list[Pass]],
                        out: dict[int, dict[Pass, np.ndarray]],
                        supersampled: dict[int, dict[Pass, np.ndarray]] | None = None) -> list:
        """One callable a group of frame passes (:func:`merge_frame_passes`), each rendering its passes of
        frames ``indices`` into ``out[i][pass]`` (canvas resolution; run them side by side); a supersampled
        group also into ``supersampled[i][pass]`` (its sub-samples; ``out`` gets the centre ones)."""
        regions: dict[int, PixelRegion | None] = {}
        parts: dict[int, np.ndarray | None] = {}
        if any(crop for crop, _, _ in groups):
            parts = {i: self._shadow_parts(i) for i in indices}
            regions = {i: None if p is None else PixelRegion.bounding(p) for i, p in parts.items()}
        if supersampled is None:
            supersampled = {i: {} for i in indices}
        return [_FrameGroup(self, indices, way, group, regions, parts, out, supersampled).render
                for way, group in groups.items()]

    # -- sun passes ---------------------------------------------------------

    def render_sun_passes(self, passes: SunPasses) -> list[list[np.ndarray]]:
        """The cast-shadow mask (canvas, bool) of each sun of each set, in order (``[set][sun]``).

        ``passes.sets`` may be any iterable: a set's processes start as soon as the kind yields it,
        while it plans the next (``passes.sets`` is then the list of the sets rendered)."""
        w, h = self.canvas_size
        sets: list[SunSet] = []

        def one(s: SunSet, part: slice) -> list[np.ndarray]:
            return render_cast_shadows(self.runner, self.scene, s.suns_enu[part], w, h, region=s.region,
                                       caster=s.caster, suns_per_frame=self.suns_per_frame)

        # Threads start as parts are submitted: never more than there are parts.
        with ThreadPoolExecutor(max_workers=max(1, passes.parallel or self.processes)) as pool:
            done = []
            for s in passes.sets:
                sets.append(s)
                per = s.suns_per_process or max(1, len(s.suns_enu))
                done += [(len(sets) - 1, pool.submit(one, s, slice(a, a + per))) for a in range(0, len(s.suns_enu), per)]
            out: list[list[np.ndarray]] = [[] for _ in sets]
            for j, fut in done:
                out[j].extend(fut.result())
        passes.sets = sets
        return out

    # -- static passes ------------------------------------------------------

    def render_static(self, passes: tuple[Pass, ...], *, cache: bool = False, supersample: int = 1) -> list[np.ndarray]:
        """Sun-independent passes over the whole canvas, no anti-aliasing, a POV-Ray process each, side by
        side; with ``cache`` read from (or stored in) the job's ``cache/``, keyed by the scene's text, files and
        size; ``supersample`` sub-samples a canvas pixel side (a canvas that many times finer, the same view).

        Apart, not as the frames of one animation: POV-Ray 3.7 spends about 0.4 s between an animation's
        frames in timed polls, so the deferred-shading buffers (three passes) took 1.5 s in one process and
        0.7 s in three, and they are the critical path of a lab preview. The pixels are the same."""
        w, h = self.canvas_size
        w, h = w * supersample, h * supersample
        # The passes do not depend on the sun; the template still wants one a frame.
        up = np.tile([0.0, 0.0, 1.0], (len(passes), 1))
        text = batch_scene_text(self.scene, up, list(passes))
        path = None
        if cache:
            # The texture files' contents are part of the scene (the text names them by index only).
            files = "".join(f"{n}:{hashlib.sha256(b).hexdigest()}\n" for n, b in sorted(self.scene.files.items()))
            path = self.store.root / GBUFFER_CACHE_DIR / (
                hashlib.sha256(f"{w}x{h}\n{files}{text}".encode()).hexdigest()[:32] + ".npy")
            images = _read_static_cache(path, (len(passes), h, w, 3))
            if images is not None:
                return images
        def one(k: int) -> np.ndarray:
            [img] = self.runner.render_batch(batch_scene_text(self.scene, up[k : k + 1], [passes[k]]), 1, w, h,
                                             antialias=False, extra_files=self.scene.files)
            return img

        with ThreadPoolExecutor(max_workers=len(passes)) as pool:
            images = list(pool.map(one, range(len(passes))))
        if path is not None:
            _write_static_cache(path, images)
        return images


@dataclass
class _FrameGroup:
    """Frame passes rendered one way (:data:`Way`) for a batch: one POV-Ray process, or one a window."""

    job: RenderJob
    indices: list[int]
    way: Way
    group: list[Pass]
    regions: dict[int, PixelRegion | None]
    parts: dict[int, np.ndarray | None]
    out: dict[int, dict[Pass, np.ndarray]]
    supersampled: dict[int, dict[Pass, np.ndarray]]

    def _put(self, i: int, p: Pass, img: np.ndarray) -> None:
        ss = self.way[2] // self.job.canvas_scale
        if ss == 1:
            self.out[i][p] = img
            return
        self.supersampled[i][p] = img
        # Canvas pixel (r, c) is sub-sample (ss·r + ss//2, ss·c + ss//2): the same ray (POV-Ray's
        # (x + ½)/width is the same fraction on either canvas, exactly).
        self.out[i][p] = np.ascontiguousarray(img[ss // 2 :: ss, ss // 2 :: ss])

    def __post_init__(self) -> None:
        self.rendered = rendered_passes(self.group)

    def render(self) -> None:
        crop, antialias, scale = self.way
        cam = self.job.render_camera
        w, h = cam.width_px * scale, cam.height_px * scale
        region = None
        todo = list(self.indices)
        if crop:
            todo = [i for i in self.indices if self.regions[i] is not None]
            for i in self.indices:
                if self.regions[i] is None:
                    # No cast shadow can be seen: every pass is known to be empty.
                    for p in self.group:
                        self._put(i, p, _blank(p, h, w))
            for i in todo:
                region = self.regions[i].union(region)
            if region is not None:
                region = region.scaled(scale)
        if not todo:
            return
        frames = [(i, p) for i in todo for p in self.rendered]
        if region is not None and self.job.region_as_window and not antialias:
            self._windowed(todo, frames, w, h, scale)
        else:
            images = self._render(self.job.scene, todo, frames, w, h, region)
            for (i, p), img in zip(frames, images):
                self._put(i, p, img)
        if self.rendered != self.group:
            for i in todo:
                self.out[i][Pass.cast] = exact_cast_shadow_mask(self.out[i][Pass.mask])

    def _render(self, scene: PreparedScene, todo: list[int], frames: list[tuple[int, Pass]], width_px: int,
                height_px: int, region: PixelRegion | None) -> list[np.ndarray]:
        job, sun = self.job, self.job.plan.sun_direction_enu
        if self.rendered == [Pass.cast]:
            return render_cast_shadows(job.runner, scene, sun[todo], width_px, height_px, region=region,
                                       suns_per_frame=job.suns_per_frame)
        if self.rendered == [Pass.mask]:
            return render_mask_passes(job.runner, scene, sun[todo], width_px, height_px, region=region,
                                      suns_per_frame=job.suns_per_frame)
        sun_i, sky_a = job.lighting
        text = batch_scene_text(scene, np.array([sun[i] for i, _ in frames]), [p for _, p in frames],
                                sun_intensities=[sun_i[i] for i, _ in frames],
                                sky_ambients=[sky_a[i] for i, _ in frames])
        return job.runner.render_batch(text, len(frames), width_px, height_px, antialias=self.way[1],
                                       region=region, bits=16, extra_files=scene.files)

    def _windowed(self, todo: list[int], frames: list[tuple[int, Pass]], w: int, h: int, scale: int) -> None:
        # A few windows, each through a camera narrowed to it (the same rays), one POV-Ray
        # process each, all at once: together they trace fewer pixels than the batch's bounding
        # box. POV-Ray's camera vectors span the screen whatever its resolution: ×scale samples
        # the same view finer.
        # Windows are cut on the canvas and scaled: a supersampled pass's window cameras are then those of
        # the canvas's, exactly, and its centre sub-samples its rays.
        base = self.job.canvas_scale
        windows = [win.scaled(scale // base) for win in self.job._windows(todo, self.parts, base)]
        full = {(i, p): _blank(p, h, w, uint8=self.rendered == [Pass.mask]) for i, p in frames}

        def one(win: PixelRegion) -> None:
            rows, cols = win.row1 - win.row0 + 1, win.col1 - win.col0 + 1
            images = self._render(window_scene(self.job.scene, win, w, h), todo, frames, cols, rows, None)
            for f, img in zip(frames, images):
                full[f][win.row0 : win.row1 + 1, win.col0 : win.col1 + 1] = img

        if len(windows) == 1:
            one(windows[0])
        else:
            with ThreadPoolExecutor(max_workers=len(windows)) as pool:
                for fut in [pool.submit(one, win) for win in windows]:
                    fut.result()
        for (i, p), img in full.items():
            self._put(i, p, img)


def _blank(p: Pass, h: int, w: int, *, uint8: bool = False) -> np.ndarray:
    """Pass ``p`` of a frame where nothing was traced: no cast shadow, no surface, black."""
    if p is Pass.cast:
        return np.zeros((h, w), dtype=bool)
    return np.zeros((h, w, 3), dtype=np.uint8 if uint8 else np.float32)
