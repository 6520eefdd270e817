"""Attached (self) shadow masks: ``attached/000000.png``, 255 where a surface faces away from the sun.

With ``output.attached_shadow_mask`` (exact method only) each frame also gets
the self-shadow mask: every surface the camera sees that faces away from the
sun (:func:`shadowgt.mask.attached_shadow_mask`). It comes from the same
exact-mask pass as the cast-shadow mask, but that pass must then be traced over
the whole image: self shadows are not bounded by the cast-shadow region. Self
shadows are not cast shadows (CONTRACT.md, ``mask``): the two masks are apart.
"""

from __future__ import annotations

import numpy as np

from shadowgt.mask import attached_shadow_mask, encode_png
from shadowgt.request import Output
from shadowgt.passes import FramePass
from shadowgt.scene import Pass
from shadowgt.store import FrameStore
from shadowgt.truth.base import FileOut, Frame, FrameFile, TruthKind

ATTACHED_DIR = "attached"
"""Folder of the self (attached) shadow masks, beside ``masks/`` (``output.attached_shadow_mask``)."""
ATTACHED_FILE = FrameFile(ATTACHED_DIR, "attached.png", "attached_url")
"""``attached/000000.png``, served as ``attached.png``."""


def attached_path(store: FrameStore, index: int):
    """Where frame ``index``'s attached-shadow mask lives: ``attached/000000.png``."""
    return ATTACHED_FILE.path(store, index)


class AttachedShadow(TruthKind):
    """The self-shadow mask of every frame (``output.attached_shadow_mask``)."""

    name = "attached"
    files = (ATTACHED_FILE,)

    @classmethod
    def active(cls, output: Output) -> bool:
        return bool(output.attached_shadow_mask)

    def frame_passes(self) -> list[FramePass]:
        return [FramePass(Pass.mask, crop=False)]

    def finish(self, frame: Frame) -> list[FileOut]:
        attached = attached_shadow_mask(frame.passes[Pass.mask])
        warp = self.job.warp
        if warp is not None:
            attached = warp.mask(attached)
        return [(ATTACHED_FILE, encode_png(attached))]

    def night(self, index: int) -> list[FileOut]:
        cam = self.job.request.camera
        return [(ATTACHED_FILE, encode_png(np.zeros((cam.height_px, cam.width_px), dtype=np.uint8)))]
