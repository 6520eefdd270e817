"""Cast-shadow masks: ``masks/000000.png``, 255 where a cast shadow falls, 0 elsewhere.

Every job makes them (CONTRACT.md, ``mask``), by one of two methods
(``output.mask_method``):

* ``"exact"``: the exact-mask pass (:attr:`shadowgt.scene.Pass.mask`) lights the
  scene with the sun casting shadows (red) and the same sun shadowless (green); a
  cast shadow is where a surface faces the sun but the sun does not reach it
  (:func:`shadowgt.mask.exact_cast_shadow_mask`). It needs no threshold and does
  not depend on how bright the sun is; its pixels matter only where a cast shadow
  can fall, so the pass is traced only there. This kind reads the cast shadow
  alone (:attr:`shadowgt.scene.Pass.cast`): one bit a sun, 48 suns a POV-Ray
  frame, unless another kind reads the whole exact-mask pass.
* ``"difference"``: the paper's method renders the image with shadows and the
  shadowless one and thresholds the drop of the largest channel
  (:func:`shadowgt.mask.difference_cast_shadow_mask`); the default threshold is
  half the weakest direct sun on the darkest surface
  (:func:`shadowgt.mask.default_difference_threshold`, :func:`darkest_albedo`).

The frame table's ``shadow_pixels`` counts the mask's cast-shadow pixels. The
mask is written last of a frame's files: a frame with its mask on disk is
complete (:attr:`shadowgt.truth.base.TruthKind.marks_done`).
"""

from __future__ import annotations

import numpy as np

from shadowgt.mask import default_difference_threshold, difference_cast_shadow_mask, encode_png
from shadowgt.request import JobRequest, MaskMethod, Output, Tree
from shadowgt.passes import FramePass
from shadowgt.scene import Pass
from shadowgt.store import FileKind
from shadowgt.truth.base import FileOut, Frame, FrameFile, TruthKind

MASK_FILE = FrameFile(FileKind.mask.value, "mask.png", "mask_url")
"""``masks/000000.png``, served as ``mask.png``."""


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


class CastShadow(TruthKind):
    """The cast-shadow mask of every frame, exact or by difference (always active)."""

    name = "cast"
    files = (MASK_FILE,)
    marks_done = True

    def __init__(self, job, options=None):
        super().__init__(job, options)
        self.exact = job.request.output.mask_method == MaskMethod.exact
        # Only the difference method's default threshold needs it (a texture's darkest texel reads the image).
        self._darkest = 1.0 if self.exact else darkest_albedo(job.request)

    @classmethod
    def active(cls, output: Output) -> bool:
        return True

    def frame_passes(self) -> list[FramePass]:
        if self.exact:
            return [FramePass(Pass.cast, crop=True)]
        aa = self.job.request.output.antialias
        return [FramePass(Pass.image, crop=True, antialias=aa), FramePass(Pass.shadowless, crop=True, antialias=aa)]

    def finish(self, frame: Frame) -> list[FileOut]:
        if self.exact:
            mask = frame.passes[Pass.cast]
        else:
            mask = difference_cast_shadow_mask(frame.passes[Pass.image], frame.passes[Pass.shadowless],
                                               threshold=self.threshold(frame.index))
        frame.cast_shadow = mask
        warp = self.job.warp
        if warp is not None:
            # Rendered undistorted on a padded canvas: resample into the distorted frame.
            mask = warp.mask(mask)
        frame.columns["shadow_pixels"] = int(mask.sum())
        return [(MASK_FILE, encode_png(mask))]

    def threshold(self, index: int) -> float:
        """The difference method's threshold for frame ``index`` (linear light): asked for, or from the sun."""
        threshold = self.job.request.output.threshold
        if threshold is None:
            plan = self.job.plan
            threshold = default_difference_threshold(
                float(plan.sun_apparent_elevation_deg[index]), self._darkest, float(self.job.lighting[0][index])
            )
        return threshold

    def night(self, index: int) -> list[FileOut]:
        cam = self.job.request.camera
        return [(MASK_FILE, encode_png(np.zeros((cam.height_px, cam.width_px), dtype=np.uint8)))]
