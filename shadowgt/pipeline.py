"""Render planned frames into masks and images: the core of a job.

``render_frames`` takes a validated request, its frame plan and the indices to
do; it groups daylight frames into batches (one POV-Ray process each), runs
several batches at once, turns each batch's renders into masks and images and
stores them. A batch that fails is split and its frames retried one by one, so
one bad frame fails alone, with POV-Ray's reason. Frames whose sun is at or
below the horizon get an all-zero mask and no render.
"""

from __future__ import annotations

import hashlib
import io
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from enum import Enum
from typing import Callable, Iterable

import numpy as np

from shadowgt import settings as cfg
from shadowgt.errors import PovrayOutputInvalid, RenderCanceled, RenderError, StorageError
from shadowgt.daylight import sequence_exposure
from shadowgt.models import DistortionOutput, JobRequest, LightingModel, MaskMethod, Tree
from shadowgt.store import FRAME_FILE_FORMAT, FileKind, FrameStore, atomic_write
from shadowgt.camera import CameraFrame, camera_frame
from shadowgt.distortion import DistortionWarp, build_warp
from shadowgt.mask import (
    attached_shadow_mask,
    default_difference_threshold,
    difference_cast_shadow_mask,
    encode_png,
    exact_cast_shadow_mask,
    linear_to_srgb8,
    unpack_exact_mask_passes,
)
from shadowgt import instances as inst
from shadowgt.penumbra import disc_sample_directions, disc_samples, penumbra_png_values, solar_disc_radius_deg
from shadowgt.plan import FramePlan
from shadowgt.povray import PovrayRunner
from shadowgt.region import PixelRegion, cast_shadow_region, cover_rectangles, reuse_keyframes, shadow_tip_pixels
from shadowgt.scene import Pass, PreparedScene, batch_scene_text, prepare_scene, shadow_casters, shadow_casters_convex
from shadowgt.shading import GBuffer, ImagesMethod, deferred_unsupported


FRAME_ATTEMPTS = 2
"""Tries of a single frame before it is marked failed (after its batch failed)."""
CANVAS_SUPERSAMPLE = 2
"""With ``output.distortion: "apply"`` the undistorted canvas is rendered at this many samples a pixel
side: the masks' nearest-neighbour resampling then moves an edge by at most ¼ pixel instead of ½, and
the images' bilinear resampling keeps chessboard corners as sharp as in an undistorted render."""
ATTACHED_DIR = "attached"
"""Folder of the self (attached) shadow masks, beside ``masks/`` (``output.attached_shadow_mask``)."""
PENUMBRA_DIR = "penumbra"
"""Folder of the penumbra fractions, beside ``masks/`` (``output.penumbra``)."""
PENUMBRA = "penumbra"
"""Key of a frame's disc-sample counts among its renders."""
PENUMBRA_PACKED_FRAMES_PER_PROCESS = 4
"""Packed frames of disc samples a POV-Ray process renders (96 samples a frame are 6 packed frames)."""
CASTERS = "casters"
"""Key of a frame's one-caster masks ({object id: blocked}) among its renders."""


def attached_path(store: FrameStore, index: int):
    """Where frame ``index``'s attached-shadow mask lives: ``attached/000000.png``."""
    if not isinstance(index, int) or index < 0:
        raise ValueError("frame index must be a non-negative int")
    return store.root / ATTACHED_DIR / FRAME_FILE_FORMAT.format(index)


def instance_path(store: FrameStore, folder: str, index: int):
    """Where frame ``index``'s id PNG lives: ``objects/000000.png`` or ``shadows/000000.png``."""
    if folder not in (inst.OBJECTS_DIR, inst.SHADOWS_DIR) or not isinstance(index, int) or index < 0:
        raise ValueError("not an instance file")
    return store.root / folder / FRAME_FILE_FORMAT.format(index)


def write_instance_files(store: FrameStore, request: JobRequest, plan: FramePlan, done: list[int]) -> None:
    """``instances.csv`` and ``annotations.json`` of a job whose frames ``done`` are rendered (``output.instances``)."""
    atomic_write(store.root / inst.INSTANCES_CSV, inst.instances_csv(request))
    frames = [(i, FRAME_FILE_FORMAT.format(i), plan.row(i)["time_utc"]) for i in sorted(done)]
    doc = inst.annotations_json(request, frames,
                                lambda i: inst.read_id_png(instance_path(store, inst.OBJECTS_DIR, i)),
                                lambda i: inst.read_id_png(instance_path(store, inst.SHADOWS_DIR, i)))
    atomic_write(store.root / inst.ANNOTATIONS_JSON, doc)


def penumbra_path(store: FrameStore, index: int):
    """Where frame ``index``'s penumbra fractions live: ``penumbra/000000.png``."""
    if not isinstance(index, int) or index < 0:
        raise ValueError("frame index must be a non-negative int")
    return store.root / PENUMBRA_DIR / FRAME_FILE_FORMAT.format(index)


class FrameStatus(str, Enum):
    pending = "pending"
    done = "done"
    failed = "failed"


@dataclass(frozen=True)
class FrameResult:
    index: int
    status: FrameStatus
    shadow_pixels: int = 0
    error: str = ""
    reused_from: int | None = None
    """The rendered frame whose files this one reuses (``output.reuse_tolerance_px``)."""


def passes_for(request: JobRequest) -> list[Pass]:
    """The renders one daylight frame needs: only what the mask and images need."""
    out = request.output
    if out.mask_method is MaskMethod.exact:
        return [Pass.mask] + ([Pass.image, Pass.shadowless] if out.images else [])
    return [Pass.image, Pass.shadowless]


GBUFFER_PASSES = (Pass.normals_pos, Pass.normals_neg, Pass.albedo)
"""The sun-independent renders deferred shading needs once a sequence (``shadowgt.shading``)."""


def resolve_images_method(request: JobRequest, method: ImagesMethod | str | None = None) -> tuple[ImagesMethod, str | None]:
    """The images method a renderer uses for ``request``, and why it is not deferred (None if it is).

    ``method`` None reads ``SHADOWGT_IMAGES_METHOD`` (default ``"deferred"``); a request that deferred
    shading cannot reproduce (:func:`shadowgt.shading.deferred_unsupported`) renders directly.
    """
    if method is None:
        from shadowgt.settings import get_settings

        method = get_settings().images_method
    method = ImagesMethod(method)
    if method is ImagesMethod.direct:
        return method, "asked for"
    reason = deferred_unsupported(request)
    return (ImagesMethod.direct, reason) if reason else (ImagesMethod.deferred, None)


def darkest_albedo(request: JobRequest) -> float:
    """The smallest largest-channel albedo of any surface (difference threshold); a texture's darkest texel."""
    from shadowgt.texture import load as load_texture

    ground = request.scene.ground
    values = [max(ground.color) if ground.texture is None else load_texture(ground.texture.asset).darkest_albedo]
    for obj in request.scene.objects:
        if isinstance(obj, Tree):
            values += [max(obj.trunk_color), max(obj.crown_color)]
        elif getattr(obj, "texture", None) is not None:
            values.append(load_texture(obj.texture.asset).darkest_albedo)
        else:
            values.append(max(obj.color))
    return max(min(values), 1e-3)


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


GBUFFER_CACHE_DIR = "cache"
"""Folder of a job's store where the deferred-shading buffers are kept, so that every chunk of the job
reads them instead of rendering them again (not part of the archive, which lists its members)."""
GBUFFER_CACHE_MAX_PIXELS = 4096 * 3072
"""Buffers of canvases larger than this are rendered again by each chunk rather than stored."""


def render_mask_passes(runner: PovrayRunner, scene: PreparedScene, sun_dirs_enu: np.ndarray, width_px: int,
                       height_px: int, *, region: PixelRegion | None = None, caster: int | None = None,
                       suns_per_frame: int = cfg.MASK_SUNS_PER_POVRAY_FRAME) -> list[np.ndarray]:
    """Exact-mask passes of the scene under each sun, packed ``suns_per_frame`` suns to a POV-Ray frame.

    Parameters
    ----------
    sun_dirs_enu : ndarray, shape (n, 3)
        Unit vectors towards each sun (ENU).
    region : PixelRegion, optional
        Trace only these pixels (the rest reads as nothing hit).
    caster : int, optional
        Only this instance (1-based id) casts shadows (:attr:`Pass.caster`).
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


def _read_gbuffer_cache(path, shape: tuple[int, ...]) -> list[np.ndarray] | None:
    """The cached buffer renders (16-bit values as POV-Ray wrote them), or None when absent or unusable."""
    try:
        raw = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError):
        return None
    if raw.shape != shape or raw.dtype != np.uint16:
        return None
    return [raw[k].astype(np.float32) * np.float32(1.0 / 65535.0) for k in range(shape[0])]


def _write_gbuffer_cache(path, passes: list[np.ndarray]) -> None:
    if passes[0].shape[0] * passes[0].shape[1] > GBUFFER_CACHE_MAX_PIXELS:
        return
    raw = np.rint(np.stack(passes) * 65535.0).astype(np.uint16)  # exactly POV-Ray's 16-bit values
    buf = io.BytesIO()
    np.save(buf, raw, allow_pickle=False)
    try:
        atomic_write(path, buf.getvalue())
    except StorageError:
        pass  # only a cache: the next chunk renders the buffers itself


class FrameRenderer:
    """Renders frames of one job into a :class:`FrameStore`."""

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
    ):
        self.exposure = exposure
        """Clear-sky images: the whole sequence's exposure (:func:`shadowgt.daylight.sequence_exposure`);
        None computes it from ``plan``, right when ``plan`` is the whole sequence, not a chunk's slice."""
        self.trace_only_shadow_region = trace_only_shadow_region
        """False traces every pixel of every pass (the benchmark measures what the region saves)."""
        self.max_windows = max(1, int(max_windows))
        """Most windows (POV-Ray processes) a batch's shadow region is traced in (1: its bounding box)."""
        self.convex_region = convex_region
        """False keeps every caster's whole shadow volume in the region, convex or not (the benchmark's knob)."""
        self.suns_per_frame = max(1, min(16, int(suns_per_frame)))
        """Suns whose exact-mask passes share one POV-Ray frame (:func:`render_mask_passes`; 1: a frame a sun)."""
        self.region_as_window = region_as_window
        """True renders a shadow region as an image of its own size through a camera narrowed to it
        (same rays); False renders the whole frame size with POV-Ray's ``+SR/+ER/+SC/+EC`` (which still
        allocates, writes and hands back every pixel: about a third of a mask frame's CPU)."""
        self.request = request
        self.plan = plan
        self.store = store
        self.runner = runner or PovrayRunner()
        self.processes = processes or cfg.default_render_processes()
        self.frames_per_process = max(1, frames_per_process)
        self.images_method, self.images_direct_reason = resolve_images_method(request, images_method)
        """``deferred``: images composed from :attr:`gbuffer` and the mask pass; ``direct``: rendered
        (``images_direct_reason`` says why)."""
        self.passes = [Pass.mask] if self.deferred else passes_for(request)
        self._gbuffer: GBuffer | None = None
        self._gbuffer_lock = threading.Lock()
        self._scene: PreparedScene | None = None
        self._scene_lock = threading.Lock()
        # Only the difference method's default threshold needs it (a texture's darkest texel reads the image).
        self._darkest = darkest_albedo(request) if request.output.mask_method is MaskMethod.difference else 1.0
        # Each caster's (transformed) bounds: meshes as placed, each building, the terrain.
        self._bounds = shadow_casters(request)
        self._convex = shadow_casters_convex(request)
        self._warp: DistortionWarp | None = None
        self._warp_built = False

    @property
    def deferred(self) -> bool:
        """Whether images are composed by deferred shading (only when the request keeps images)."""
        return self.images_method is ImagesMethod.deferred

    @property
    def gbuffer(self) -> GBuffer:
        """The sequence's normal and albedo buffers at canvas resolution, rendered on first use
        (one POV-Ray process of three full frames; no anti-aliasing, like the mask pass)."""
        with self._gbuffer_lock:
            if self._gbuffer is None:
                cam = self.render_camera
                scale = self.canvas_scale
                w, h = cam.width_px * scale, cam.height_px * scale
                # The buffers do not depend on the sun; the template still wants one a frame.
                up = np.tile([0.0, 0.0, 1.0], (len(GBUFFER_PASSES), 1))
                text = batch_scene_text(self.scene, up, list(GBUFFER_PASSES))
                # The texture files' contents are part of the scene (the text names them by index only).
                files = "".join(f"{n}:{hashlib.sha256(b).hexdigest()}\n" for n, b in sorted(self.scene.files.items()))
                cache = self.store.root / GBUFFER_CACHE_DIR / (
                    hashlib.sha256(f"{w}x{h}\n{files}{text}".encode()).hexdigest()[:32] + ".npy")
                passes = _read_gbuffer_cache(cache, (len(GBUFFER_PASSES), h, w, 3))
                if passes is None:
                    passes = self.runner.render_batch(text, len(GBUFFER_PASSES), w, h, antialias=False,
                                                      extra_files=self.scene.files)
                    _write_gbuffer_cache(cache, passes)
                self._gbuffer = GBuffer.from_passes(*passes)
            return self._gbuffer

    def _deferred_images(self, index: int, cast_shadow: np.ndarray, *, srgb8: bool) -> tuple[np.ndarray, np.ndarray]:
        """Frame ``index``'s image with shadows and shadowless one, composed at canvas resolution:
        8-bit sRGB, or linear light (to be resampled into a distorted frame first)."""
        gb = self.gbuffer
        sun = self.scene.transform.direction(self.plan.sun_direction_enu[index])
        if srgb8:
            return gb.compose_srgb8(sun, cast_shadow)
        return gb.compose(sun, cast_shadow), gb.compose(sun, None)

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
    def scene(self) -> PreparedScene:
        with self._scene_lock:
            if self._scene is None:
                warp = self._warp_locked()
                self._scene = prepare_scene(self.request, warp.render_camera if warp is not None else None)
            return self._scene

    # -- one batch -------------------------------------------------------

    @property
    def _region_convex(self) -> list[bool] | None:
        """Which casters :func:`shadowgt.region.cast_shadow_region` may treat as convex (None: none)."""
        return self._convex if self.convex_region else None

    def _shadow_parts(self, index: int) -> np.ndarray | None:
        """The boxes (rows and columns, inclusive) whose union holds frame ``index``'s cast shadows."""
        return cast_shadow_region(self.scene.camera, self._bounds, self.plan.sun_direction_enu[index],
                                  self.request.scene.ground.z_m, self._region_convex, boxes_only=True)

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

    def _render_passes(self, indices: list[int]) -> dict[int, dict[Pass, np.ndarray]]:
        """Render every pass the frames need, in as few POV-Ray processes as the options allow.

        Passes whose pixels matter only where a cast shadow can fall (the exact
        mask; the difference pair when no images are kept) are traced only in
        that region, and not at all when no cast shadow can be seen. The
        attached-shadow mask needs the whole mask pass (self shadows are not
        bounded by the cast-shadow region). The mask pass is never anti-aliased.
        """
        cam = self.render_camera
        sun = self.plan.sun_direction_enu
        out_opts = self.request.output
        aa = out_opts.antialias
        # Each pass has a way to be rendered: (cropped to the shadow region, anti-aliased, supersampling).
        # Passes that share one share a POV-Ray process.
        scale = self.canvas_scale
        region_ok = self.trace_only_shadow_region
        mask_way = (region_ok and not out_opts.attached_shadow_mask, False, scale)
        image_way = (region_ok and not out_opts.images, aa, scale)
        groups: dict[tuple[bool, bool, int], list[Pass]] = {}
        for p in self.passes:
            groups.setdefault(mask_way if p is Pass.mask else image_way, []).append(p)
        out: dict[int, dict[Pass, np.ndarray]] = {i: {} for i in indices}
        regions: dict[int, PixelRegion | None] = {}
        parts: dict[int, np.ndarray | None] = {}
        if any(crop for crop, _, _ in groups):
            parts = {i: self._shadow_parts(i) for i in indices}
            regions = {i: None if p is None else PixelRegion.bounding(p) for i, p in parts.items()}

        def render_group(way: tuple[bool, bool, int], group: list[Pass]) -> None:
            crop, antialias, scale = way
            w, h = cam.width_px * scale, cam.height_px * scale
            region = None
            todo = list(indices)
            if crop:
                todo = [i for i in indices if regions[i] is not None]
                blank = np.zeros((h, w, 3), dtype=np.float32)
                for i in indices:
                    if regions[i] is None:
                        # No cast shadow can be seen: every pass is known to be empty.
                        out[i].update({p: blank for p in group})
                for i in todo:
                    region = regions[i].union(region)
                if region is not None:
                    region = region.scaled(scale)
            if not todo:
                return
            frames = [(i, p) for i in todo for p in group]
            sun_i, sky_a = self.lighting
            masks_only = group == [Pass.mask]

            def render(scene: PreparedScene, width_px: int, height_px: int,
                       region: PixelRegion | None) -> list[np.ndarray]:
                if masks_only:
                    return render_mask_passes(self.runner, scene, sun[todo], width_px, height_px, region=region,
                                              suns_per_frame=self.suns_per_frame)
                text = batch_scene_text(scene, np.array([sun[i] for i, _ in frames]), [p for _, p in frames],
                                        sun_intensities=[sun_i[i] for i, _ in frames],
                                        sky_ambients=[sky_a[i] for i, _ in frames])
                return self.runner.render_batch(text, len(frames), width_px, height_px, antialias=antialias,
                                                region=region, bits=16, extra_files=scene.files)

            if region is not None and self.region_as_window and not antialias:
                # A few windows, each through a camera narrowed to it (the same rays), one POV-Ray
                # process each, all at once: together they trace fewer pixels than the batch's bounding
                # box. POV-Ray's camera vectors span the screen whatever its resolution: ×scale samples
                # the same view finer.
                windows = self._windows(todo, parts, scale)
                full = {f: np.zeros((h, w, 3), dtype=np.uint8 if masks_only else np.float32) for f in frames}

                def one(win: PixelRegion) -> None:
                    rows, cols = win.row1 - win.row0 + 1, win.col1 - win.col0 + 1
                    images = render(window_scene(self.scene, win, w, h), cols, rows, None)
                    for f, img in zip(frames, images):
                        full[f][win.row0 : win.row1 + 1, win.col0 : win.col1 + 1] = img

                if len(windows) == 1:
                    one(windows[0])
                else:
                    with ThreadPoolExecutor(max_workers=len(windows)) as pool:
                        for fut in [pool.submit(one, win) for win in windows]:
                            fut.result()
                for (i, p), img in full.items():
                    out[i][p] = img
                return
            images = render(self.scene, w, h, region)
            for (i, p), img in zip(frames, images):
                out[i][p] = img

        jobs = [lambda way=way, group=group: render_group(way, group) for way, group in groups.items()]
        if out_opts.instances:
            def casters_job():
                for i, blocked in self._render_casters(indices).items():
                    out[i][CASTERS] = blocked

            jobs.append(casters_job)
        if out_opts.penumbra:
            def penumbra_job():
                for i, counts in self._render_penumbra(indices).items():
                    out[i][PENUMBRA] = counts

            jobs.append(penumbra_job)
        if len(jobs) == 1:
            jobs[0]()
        else:
            # Different ways need different POV-Ray processes: run them side by side, not one
            # after the other (a process mostly waits).
            with ThreadPoolExecutor(max_workers=len(jobs)) as pool:
                for f in [pool.submit(job) for job in jobs]:
                    f.result()
        return out

    def object_ids(self) -> np.ndarray:
        """The object seen at each pixel (1-based ids, 0 ground or sky), rendered once: the camera and scene are static."""
        with self._scene_lock:
            ids = getattr(self, "_object_ids", None)
        if ids is not None:
            return ids
        cam = self.render_camera
        scale = self.canvas_scale
        text = batch_scene_text(self.scene, np.array([[0.0, 0.0, 1.0]]), [Pass.objects])
        [img] = self.runner.render_batch(text, 1, cam.width_px * scale, cam.height_px * scale, antialias=False,
                                         extra_files=self.scene.files)
        ids = np.rint(img[..., 0].astype(np.float64) * 65535.0).astype(np.uint16)
        warp = self.warp
        if warp is not None:
            ids = warp.mask(ids)
        with self._scene_lock:
            self._object_ids = ids
        return ids

    @property
    def instance_solids(self) -> list:
        """Each instance with its hull points and casters' bounds (:func:`shadowgt.instances.instance_solids`), once."""
        with self._scene_lock:
            solids = getattr(self, "_instance_solids", None)
            if solids is None:
                solids = self._instance_solids = inst.instance_solids(self.request)
        return solids

    def _render_casters(self, indices: list[int]) -> dict[int, dict[int, np.ndarray]]:
        """Per frame and instance, where that instance alone casts a shadow (canvas pixels).

        One POV-Ray process an instance, for all the batch's frames (packed
        ``suns_per_frame`` to a POV-Ray frame), traced only in the union of that
        instance's shadow regions over them.
        """
        cam = self.render_camera
        scale = self.canvas_scale
        w, h = cam.width_px * scale, cam.height_px * scale
        sun = self.plan.sun_direction_enu
        ground_z = self.request.scene.ground.z_m
        out: dict[int, dict[int, np.ndarray]] = {i: {} for i in indices}
        # Each instance's casters: a building feature's own polygons one by one (a box round the
        # whole block, or even round one feature's MultiPolygon, would trace far more).
        instance_casters = [bounds for _, _, bounds in self.instance_solids]

        def one(k: int) -> None:
            frames, region = [], None
            for i in indices:
                r = cast_shadow_region(self.scene.camera, instance_casters[k - 1], sun[i], ground_z)
                if r is not None or not self.trace_only_shadow_region:
                    frames.append(i)
                    region = None if not self.trace_only_shadow_region else r.union(region)
            if not frames:
                return
            if region is not None:
                region = region.scaled(scale)
            images = render_mask_passes(self.runner, self.scene, sun[frames], w, h, region=region, caster=k,
                                        suns_per_frame=self.suns_per_frame)
            for i, img in zip(frames, images):
                out[i][k] = exact_cast_shadow_mask(img)

        ids = list(range(1, len(instance_casters) + 1))
        with ThreadPoolExecutor(max_workers=max(1, min(8, len(ids)))) as pool:
            for f in [pool.submit(one, k) for k in ids]:
                f.result()
        return out

    @property
    def lighting(self) -> tuple[np.ndarray, np.ndarray]:
        """Each frame's sun intensity and sky ambient in the images (``scene.lighting``; :mod:`shadowgt.daylight`)."""
        if getattr(self, "_lighting", None) is None:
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

    @property
    def disc_radius_deg(self) -> np.ndarray:
        """The solar disc's angular radius at each planned frame, degrees (from the Earth–Sun distance)."""
        if getattr(self, "_disc_radius", None) is None:
            base, first = getattr(self.plan, "plan", self.plan), getattr(self.plan, "first", 0)
            radius = np.zeros(first + len(base))
            radius[first:] = solar_disc_radius_deg(base.times_utc)
            self._disc_radius = radius
        return self._disc_radius

    def _render_penumbra(self, indices: list[int]) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Per frame, the share of the solar disc (weighted samples) that finds each canvas pixel in a cast
        shadow, and how many samples (rim ones too) do.

        Each sample is an exact-mask pass under a parallel sun along that
        direction, traced only in the union of the samples' shadow regions;
        the samples are packed ``suns_per_frame`` to a POV-Ray frame and spread
        over processes of ``PENUMBRA_PACKED_FRAMES_PER_PROCESS`` frames each.
        """
        cam = self.render_camera
        scale = self.canvas_scale
        n = self.request.output.penumbra_samples
        w, h = cam.width_px * scale, cam.height_px * scale
        ground_z = self.request.scene.ground.z_m
        sun = self.plan.sun_direction_enu
        _, weights = disc_samples(n)
        counts = {i: (np.zeros((h, w), dtype=np.float64), np.zeros((h, w), dtype=np.uint16)) for i in indices}
        dirs = {i: disc_sample_directions(sun[i], float(self.disc_radius_deg[i]), n) for i in indices}
        region = None
        todo = list(indices)
        if self.trace_only_shadow_region:
            todo = []
            for i in indices:
                rs = [cast_shadow_region(self.scene.camera, self._bounds, d, ground_z, self._region_convex)
                      for d in dirs[i]]
                rs = [r for r in rs if r is not None]
                if rs:
                    todo.append(i)
                    for r in rs:
                        region = r.union(region)
            if region is not None:
                region = region.scaled(scale)
        if not todo:
            return counts
        frames = [(i, k) for i in todo for k in range(n)]
        suns = np.array([dirs[i][k] for i, k in frames])
        # POV-Ray waits about a quarter of a second between animation frames whatever their work: the
        # samples go to several processes at once, each with a few packed frames.
        per = self.suns_per_frame * PENUMBRA_PACKED_FRAMES_PER_PROCESS
        parts = [slice(j, j + per) for j in range(0, len(suns), per)]

        def one(part: slice) -> list[np.ndarray]:
            images = render_mask_passes(self.runner, self.scene, suns[part], w, h, region=region,
                                        suns_per_frame=self.suns_per_frame)
            return [exact_cast_shadow_mask(img) for img in images]

        with ThreadPoolExecutor(max_workers=max(1, min(len(parts), self.processes))) as pool:
            hits = [h for f in [pool.submit(one, part) for part in parts] for h in f.result()]
        # Summed in sample order, whatever order the processes end in: the same fractions every run.
        for (i, k), hit in zip(frames, hits):
            counts[i][0][hit] += weights[k]
            counts[i][1][hit] += 1
        return counts

    def _finish_frame(self, index: int, renders: dict[Pass, np.ndarray]) -> FrameResult:
        out = self.request.output
        warp = self.warp
        attached = None
        if out.mask_method is MaskMethod.exact:
            mask = exact_cast_shadow_mask(renders[Pass.mask])
            if self.deferred:
                renders = dict(renders)
                renders[Pass.image], renders[Pass.shadowless] = self._deferred_images(index, mask, srgb8=warp is None)
            if out.attached_shadow_mask:
                attached = attached_shadow_mask(renders[Pass.mask])
        else:
            threshold = out.threshold
            if threshold is None:
                threshold = default_difference_threshold(
                    float(self.plan.sun_apparent_elevation_deg[index]), self._darkest, float(self.lighting[0][index])
                )
            mask = difference_cast_shadow_mask(renders[Pass.image], renders[Pass.shadowless], threshold=threshold)
        if warp is not None:
            # Rendered undistorted on a padded canvas: resample into the distorted frame.
            mask = warp.mask(mask)
            attached = None if attached is None else warp.mask(attached)
        if out.images:
            for kind, p in ((FileKind.image, Pass.image), (FileKind.shadowless, Pass.shadowless)):
                img = renders[p] if warp is None else warp.image(renders[p])
                if img.dtype != np.uint8:  # deferred shading hands over 8-bit sRGB already
                    img = linear_to_srgb8(img)
                self.store.write_frame_file(kind, index, encode_png(img))
        if attached is not None:
            atomic_write(attached_path(self.store, index), encode_png(attached))
        if CASTERS in renders:
            if not hasattr(self, "_hulls"):
                self._hulls = {i.id: hull for i, hull, _ in self.instance_solids}
            canvas_mask = exact_cast_shadow_mask(renders[Pass.mask])
            shadows = inst.nearest_occluder(renders[CASTERS], self._hulls, self.plan.sun_direction_enu[index],
                                            canvas_mask)
            if warp is not None:
                shadows = warp.mask(shadows)
            atomic_write(instance_path(self.store, inst.OBJECTS_DIR, index), inst.encode_id_png(self.object_ids()))
            atomic_write(instance_path(self.store, inst.SHADOWS_DIR, index), inst.encode_id_png(shadows))
        if PENUMBRA in renders:
            fraction, samples = renders[PENUMBRA]
            if warp is not None:
                fraction, samples = warp.mask(fraction), warp.mask(samples)
            png = penumbra_png_values(fraction, samples, self.request.output.penumbra_samples)
            atomic_write(penumbra_path(self.store, index), encode_png(png))
        self.store.write_frame_file(FileKind.mask, index, encode_png(mask))
        return FrameResult(index, FrameStatus.done, int(mask.sum()))

    def _night_frame(self, index: int) -> FrameResult:
        cam = self.request.camera
        empty = np.zeros((cam.height_px, cam.width_px), dtype=np.uint8)
        if self.request.output.images:
            # The sun is down: no direct light, the sky alone lights nothing we model.
            black = encode_png(np.zeros((cam.height_px, cam.width_px, 3), dtype=np.uint8))
            self.store.write_frame_file(FileKind.image, index, black)
            self.store.write_frame_file(FileKind.shadowless, index, black)
        if self.request.output.attached_shadow_mask:
            atomic_write(attached_path(self.store, index), encode_png(empty))
        if self.request.output.penumbra:
            atomic_write(penumbra_path(self.store, index), encode_png(empty))
        if self.request.output.instances:
            atomic_write(instance_path(self.store, inst.OBJECTS_DIR, index), inst.encode_id_png(self.object_ids()))
            atomic_write(instance_path(self.store, inst.SHADOWS_DIR, index), inst.encode_id_png(empty))
        self.store.write_frame_file(FileKind.mask, index, encode_png(empty))
        return FrameResult(index, FrameStatus.done, 0)

    def render_batch(self, indices: list[int]) -> list[FrameResult]:
        """Render a batch; on failure retry its frames one by one, each up to
        ``FRAME_ATTEMPTS`` times, so one bad frame fails alone with its reason."""
        try:
            renders = self._render_passes(indices)
            return [self._finish_frame(i, renders[i]) for i in indices]
        except RenderError as e:
            if len(indices) > 1:
                return [r for i in indices for r in self.render_batch([i])]
            error = e
        for _ in range(FRAME_ATTEMPTS - 1):
            try:
                renders = self._render_passes(indices)
                return [self._finish_frame(indices[0], renders[indices[0]])]
            except RenderError as e:
                error = e
        return [FrameResult(indices[0], FrameStatus.failed, 0, str(error))]

    # -- many frames -----------------------------------------------------

    def batches(self, indices: Iterable[int]) -> tuple[list[int], list[list[int]]]:
        """Split indices into night frames and daylight batches."""
        up = self.plan.sun_up
        night = [i for i in indices if not up[i]]
        day = [i for i in indices if up[i]]
        # When every pass is an exact-mask pass (images deferred or off), k suns share a POV-Ray frame:
        # a batch then holds whole packed frames, and frames_per_process counts POV-Ray frames.
        k = self.suns_per_frame if self.passes == [Pass.mask] else 1
        n = self.frames_per_process * k
        # Enough batches to keep every process busy, each at most n frames; at least one packed frame
        # each, since a POV-Ray process costs about as much CPU to start as a packed frame to trace.
        per = max(k, -(-len(day) // self.processes))
        per = max(1, min(n, -(-per // k) * k))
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
        indices = list(indices)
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
            with ThreadPoolExecutor(max_workers=min(self.processes, len(batches)) + self.deferred) as pool:
                if self.deferred:
                    # Render the buffers beside the first mask batches instead of before them (a POV-Ray
                    # process mostly waits); a failure here is met again, and reported, by the batches.
                    pool.submit(self._warm_gbuffer)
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
            done = {r.index: r for r in results if r.status is FrameStatus.done}
            for target, source in sorted(reuse.items()):
                src = done.get(source)
                if src is None:
                    report(self.render_batch([target]))
                    continue
                if self.request.output.attached_shadow_mask:
                    src_attached = attached_path(self.store, source)
                    if src_attached.is_file():
                        atomic_write(attached_path(self.store, target), src_attached.read_bytes())
                if self.request.output.instances:
                    for folder in (inst.OBJECTS_DIR, inst.SHADOWS_DIR):
                        src_ids = instance_path(self.store, folder, source)
                        if src_ids.is_file():
                            atomic_write(instance_path(self.store, folder, target), src_ids.read_bytes())
                for kind in FileKind:
                    self.store.copy_frame_file(kind, source, target)
                report([FrameResult(target, FrameStatus.done, src.shadow_pixels, reused_from=source)])
        return sorted(results, key=lambda r: r.index)

    def _warm_gbuffer(self) -> None:
        try:
            self.gbuffer
        except RenderError:
            pass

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
        ground_z = self.request.scene.ground.z_m
        tips = np.stack([shadow_tip_pixels(self.scene.camera, self._bounds, sun[i], ground_z) for i in day])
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
