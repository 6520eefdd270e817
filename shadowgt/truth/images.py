"""Beauty images: ``images/000000.png`` (with shadows) and ``shadowless/000000.png``, 8-bit sRGB.

With ``output.images`` (the default) each frame gets the image rendered with
the sun casting shadows and the same image with a shadowless sun, made in one
of two ways (:class:`shadowgt.shading.ImagesMethod`, ``SHADOWGT_IMAGES_METHOD``):

* ``"deferred"`` (the default): composed in numpy from the sequence's
  normal and albedo buffers (:class:`shadowgt.shading.GBuffer`, three static
  passes rendered once a sequence and kept in the job's ``cache/``) and the
  frame's exact cast-shadow mask, which the cast-shadow kind has already made:
  no POV-Ray pass a frame of its own;
* ``"direct"``: two more POV-Ray passes a frame, traced over every pixel and
  anti-aliased with ``output.antialias`` by POV-Ray's adaptive ``+A``. Requests
  that deferred shading cannot reproduce (:func:`shadowgt.shading.deferred_unsupported`:
  the difference method, anti-aliased images over ``IMAGES_SUPERSAMPLED_MAX_SAMPLES``)
  always render directly; :func:`resolve_images_method` says which and why.

With ``output.antialias`` deferred images are supersampled: the buffers and the
frame's exact-mask pass (asked for with ``supersample=3``: the cast-shadow kind
gets its centre sub-samples, the pixel centres' rays) are rendered 3 times finer
a side, and each pixel is the mean of its 3 × 3 composed sub-samples in linear
light.

A frame whose sun is down gets black images (the sky alone lights nothing
modelled). With ``output.distortion: "apply"`` the images are resampled from the
canvas into the distorted frame (bilinear) before the sRGB conversion.
"""

from __future__ import annotations

import threading

import numpy as np

from shadowgt.errors import RenderError
from shadowgt.mask import encode_png, exact_cast_shadow_mask, linear_to_srgb8
from shadowgt.request import JobRequest, Output
from shadowgt.passes import FramePass
from shadowgt.scene import Pass
from shadowgt.shading import GBuffer, ImagesMethod, deferred_unsupported, images_supersample
from shadowgt.store import FileKind
from shadowgt.truth.base import FileOut, Frame, FrameFile, TruthKind

IMAGE_FILE = FrameFile(FileKind.image.value, "image.png", "image_url")
"""``images/000000.png``, served as ``image.png``."""
SHADOWLESS_FILE = FrameFile(FileKind.shadowless.value, "shadowless.png", "shadowless_url")
"""``shadowless/000000.png``, served as ``shadowless.png``."""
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


class Images(TruthKind):
    """The image with shadows and the shadowless one of every frame (``output.images``).

    Options: ``images_method`` (:func:`resolve_images_method`).
    """

    name = "images"
    files = (IMAGE_FILE, SHADOWLESS_FILE)

    def __init__(self, job, options=None):
        super().__init__(job, options)
        self.images_method, self.images_direct_reason = resolve_images_method(job.request,
                                                                              self.options.get("images_method"))
        """``deferred``: images composed from :attr:`gbuffer` and the mask pass; ``direct``: rendered
        (``images_direct_reason`` says why)."""
        self.supersample = images_supersample(job.request) if self.deferred else 1
        """Sub-samples a pixel side of deferred images (3 anti-aliased: the buffers and the mask pass
        rendered that much finer; 1: pixel centres)."""
        self._gbuffer: GBuffer | None = None
        self._gbuffer_lock = threading.Lock()

    @classmethod
    def active(cls, output: Output) -> bool:
        return bool(output.images)

    @property
    def deferred(self) -> bool:
        """Whether images are composed by deferred shading (only when the request keeps images)."""
        return self.images_method is ImagesMethod.deferred

    def frame_passes(self) -> list[FramePass]:
        if self.deferred:
            if self.supersample == 1:
                return []  # the cast-shadow kind's exact-mask pass is all a frame needs
            # The same pass, finer: its sub-samples shade the images, its centre ones are the mask.
            return [FramePass(Pass.mask, crop=True, supersample=self.supersample)]
        aa = self.job.request.output.antialias
        return [FramePass(Pass.image, crop=False, antialias=aa), FramePass(Pass.shadowless, crop=False, antialias=aa)]

    def warm_up(self):
        # Render the buffers beside the first mask batches instead of before them (a POV-Ray
        # process mostly waits); a failure here is met again, and reported, by the batches.
        return self._warm_gbuffer if self.deferred else None

    def _warm_gbuffer(self) -> None:
        try:
            self.gbuffer
        except RenderError:
            pass

    @property
    def gbuffer(self) -> GBuffer:
        """The sequence's normal and albedo buffers at canvas resolution (× :attr:`supersample` a side),
        rendered on first use (one POV-Ray process of three full frames, one ray a sample)."""
        with self._gbuffer_lock:
            if self._gbuffer is None:
                k = self.supersample
                self._gbuffer = GBuffer.from_passes(*self.job.render_static(GBUFFER_PASSES, cache=True, supersample=k),
                                                    supersample=k)
            return self._gbuffer

    def _deferred_images(self, index: int, cast_shadow: np.ndarray, *, srgb8: bool) -> tuple[np.ndarray, np.ndarray]:
        """Frame ``index``'s image with shadows and shadowless one, composed at canvas resolution:
        8-bit sRGB, or linear light (to be resampled into a distorted frame first)."""
        gb = self.gbuffer
        sun = self.job.scene.transform.direction(self.job.plan.sun_direction_enu[index])
        # The frame's own lighting, as the direct passes get it (clear sky: its DNI and DHI, exposed).
        sun_i, sky_a = self.job.lighting
        light = {"sun_intensity": float(sun_i[index]), "sky_ambient": float(sky_a[index])}
        if srgb8:
            return gb.compose_srgb8(sun, cast_shadow, **light)
        return gb.compose(sun, cast_shadow, **light), gb.compose(sun, None, **light)

    def finish(self, frame: Frame) -> list[FileOut]:
        warp = self.job.warp
        if self.deferred:
            cast = frame.cast_shadow
            if self.supersample > 1:
                cast = exact_cast_shadow_mask(frame.supersampled[Pass.mask])
            pair = self._deferred_images(frame.index, cast, srgb8=warp is None)
        else:
            pair = frame.passes[Pass.image], frame.passes[Pass.shadowless]
        out = []
        for f, img in zip((IMAGE_FILE, SHADOWLESS_FILE), pair):
            if warp is not None:
                img = warp.image(img)
            if img.dtype != np.uint8:  # deferred shading hands over 8-bit sRGB already
                img = linear_to_srgb8(img)
            out.append((f, encode_png(img)))
        return out

    def night(self, index: int) -> list[FileOut]:
        cam = self.job.request.camera
        # The sun is down: no direct light, the sky alone lights nothing we model.
        black = encode_png(np.zeros((cam.height_px, cam.width_px, 3), dtype=np.uint8))
        return [(IMAGE_FILE, black), (SHADOWLESS_FILE, black)]
