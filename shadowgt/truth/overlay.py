"""Footage overlays: ``overlays/000000.png`` and ``footage/000000.jpg``, for a job timed by footage.

A job timed by footage (``time: {"footage": ...}``) renders each frame at a footage frame's instant,
in the footage's pixel grid. This kind decodes that footage frame as the frame's truth is finished
(:class:`shadowgt.footage.decode.FrameReader`: one decoder for the job's renderer, continuing
forward between frames, seeking by pts otherwise) and writes

* ``footage/000000.jpg``: the footage frame itself (JPEG, quality ``FOOTAGE_JPEG_QUALITY``; the
  archive's ``footage/``), served as ``footage.jpg``;
* ``overlays/000000.png``: today's overlay (:func:`shadowgt.overlay.footage_overlay`): the cast
  shadows tinted and outlined, the objects' outlines, every other pixel the footage's own, bit for
  bit; served as ``footage-overlay.png``.

Where the objects are comes from the instance-id pass (a static pass, rendered once a job and
kept in its ``cache/``): a pixel is an object's where an id is seen. It is kept as ``objects.png``
(255 where an object is seen). A night frame's overlay is the footage with the objects' outlines;
a reused frame (``output.reuse_tolerance_px``) gets its own footage frame under the mask it reuses.

The kind is active for a footage-timed request (:meth:`FootageOverlay.active_for`), whatever its
``output`` block says; its footage is the renderer's ``footage`` option (a
:class:`~shadowgt.footage.reference.FootageRef`), else found from the request
(:func:`~shadowgt.footage.reference.local_footage`: a file path, or an id in the data directory).
"""

from __future__ import annotations

import io
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shadowgt.errors import FootageError, RenderError, StorageError
from shadowgt.mask import encode_png, read_mask_png
from shadowgt.request import JobRequest, Output, RequestFieldError, TimeFootage
from shadowgt.overlay import OBJECTS_FILE, footage_overlay
from shadowgt.scene import Pass
from shadowgt.store import FrameStore, atomic_write
from shadowgt.truth.base import FileOut, Frame, FrameFile, TruthKind

FOOTAGE_JPEG_QUALITY = 92
"""JPEG quality of the footage frames kept with a footage-timed job (the source is lossy video anyway)."""


@dataclass(frozen=True)
class JpegFrameFile(FrameFile):
    """A frame file kept as JPEG: ``<folder>/000000.jpg``."""

    def path(self, store: FrameStore, index: int) -> Path:
        return super().path(store, index).with_suffix(".jpg")


FOOTAGE_FILE = JpegFrameFile("footage", "footage.jpg", "footage_url")
"""``footage/000000.jpg``: the footage frame a footage-timed job's frame was rendered at."""
OVERLAY_FILE = FrameFile("overlays", "footage-overlay.png", "footage_overlay_url")
"""``overlays/000000.png``: the footage frame with the frame's cast shadows and the objects' outlines."""


def jpeg(rgb: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="JPEG", quality=FOOTAGE_JPEG_QUALITY)
    return buf.getvalue()


class FootageOverlay(TruthKind):
    """The footage under each frame of a footage-timed job, with its shadows over it."""

    name = "footage_overlay"
    files = (FOOTAGE_FILE, OVERLAY_FILE)

    def __init__(self, job, options=None):
        super().__init__(job, options)
        self._lock = threading.Lock()
        self._objects: np.ndarray | None = None
        self._reader = None

    @classmethod
    def active(cls, output: Output) -> bool:
        return False  # never from the output block alone: see active_for

    @classmethod
    def active_for(cls, request: JobRequest) -> bool:
        return isinstance(request.time, TimeFootage)

    # -- what it needs, once ----------------------------------------------------------------

    def reader(self):
        """The footage's frame reader, opened on first use."""
        with self._lock:
            if self._reader is None:
                from shadowgt.footage.decode import FrameReader
                from shadowgt.footage.reference import local_footage

                ref = self.options.get("footage") or local_footage(self.job.request, camera=False)
                self._reader = FrameReader(ref.source, ref.info)
            return self._reader

    def objects(self) -> np.ndarray:
        """Where the objects are seen, ``(H, W)`` bool: the instance-id pass (static, cached), warped
        like the masks; kept as ``objects.png``."""
        path = self.job.store.root / OBJECTS_FILE
        with self._lock:
            if self._objects is None:
                if path.is_file():
                    self._objects = read_mask_png(path)
                else:
                    [img] = self.job.render_static((Pass.objects,), cache=True)
                    seen = img[..., 0] > 0
                    warp = self.job.warp
                    self._objects = seen if warp is None else warp.mask(seen)
                    atomic_write(path, encode_png(self._objects))
            return self._objects

    def warm_up(self):
        return self.objects

    # -- a frame --------------------------------------------------------------------------

    def _files(self, index: int, mask: np.ndarray) -> list[FileOut]:
        n = int(self.job.plan.footage_frame[index])
        try:
            rgb = self.reader().read(n)
        except (FootageError, RequestFieldError, StorageError) as e:
            # The frame fails with the reason (a footage gone, a frame that no longer decodes).
            raise RenderError(f"footage frame {n}: {getattr(e, 'msg', e)}") from e
        return [(FOOTAGE_FILE, jpeg(rgb)), (OVERLAY_FILE, encode_png(footage_overlay(rgb, mask, self.objects())))]

    def finish(self, frame: Frame) -> list[FileOut]:
        mask = frame.cast_shadow
        warp = self.job.warp
        if warp is not None:
            mask = warp.mask(mask)
        return self._files(frame.index, mask)

    def night(self, index: int) -> list[FileOut]:
        cam = self.job.request.camera
        return self._files(index, np.zeros((cam.height_px, cam.width_px), dtype=bool))

    def reuse(self, source: int, target: int) -> None:
        # The mask is the rendered frame's; the footage is the target's own.
        from shadowgt.store import FileKind

        mask = read_mask_png(self.job.store.frame_path(FileKind.mask, source))
        for f, data in self._files(target, mask):
            atomic_write(f.path(self.job.store, target), data)

    def close(self) -> None:
        with self._lock:
            if self._reader is not None:
                self._reader.close()
                self._reader = None
