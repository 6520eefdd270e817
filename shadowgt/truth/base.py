"""The interface a kind of truth implements, and what the pipeline hands it.

A kind of truth (the cast-shadow mask, the images, the attached-shadow mask,
the penumbra, the instance ids) is a subclass of :class:`TruthKind`. It says,
from the request alone, whether a job asks for it (:meth:`TruthKind.active`);
which per-frame files it writes (:attr:`TruthKind.files`, each a
:class:`FrameFile`: folder, name on the HTTP API, frame-table URL column,
whether its bytes count to a key's quota) and which per-job files
(:attr:`TruthKind.job_files`); and, bound to one job's renderer, which POV-Ray
passes it needs for a batch and what it makes of their results:

* :meth:`TruthKind.frame_passes`: passes a frame under the frame's own sun
  (:class:`shadowgt.passes.FramePass`: which pass, whether it may be traced only
  where a cast shadow can fall, anti-aliased or not). The pipeline merges the
  kinds' asks, packs and windows them (:mod:`shadowgt.passes`).
* :meth:`TruthKind.sun_passes` and :meth:`TruthKind.collect`: exact-mask passes
  under suns of its own choosing or with one caster (:class:`shadowgt.passes.SunSet`),
  rendered beside the frame passes; their cast-shadow masks come back to
  ``collect``, which makes one value a frame of them (:attr:`Frame.extras`).
* static passes (the sun does not move them) through
  :meth:`shadowgt.passes.RenderJob.render_static`, rendered when first needed;
  :meth:`TruthKind.warm_up` may start them beside the first batches.

Then, frame by frame, :meth:`TruthKind.finish` turns a :class:`Frame` (the
renders) into file contents and frame-table columns; :meth:`TruthKind.night`
does the same for a frame whose sun is down (nothing rendered) and
:meth:`TruthKind.reuse` for a frame that reuses an earlier one
(``output.reuse_tolerance_px``). :meth:`TruthKind.write_job_files` writes the
per-job files once the job's frames are done.

Kinds finish a frame in the registry's order (:data:`shadowgt.truth.KINDS`): a
later one may read what an earlier one left on the frame (the cast-shadow kind,
first, leaves :attr:`Frame.cast_shadow`). The pipeline writes the files of a
kind with :attr:`TruthKind.marks_done` (the mask) last, so a frame whose mask is
on disk has all its files.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar, Mapping

import numpy as np

from shadowgt.errors import StorageError
from shadowgt.request import JobRequest, Output
from shadowgt.passes import FramePass, RenderJob, SunPasses
from shadowgt.scene import Pass
from shadowgt.store import FRAME_FILE_FORMAT, FrameStore, atomic_write


@dataclass(frozen=True)
class FrameFile:
    """One file a frame of a kind of truth: ``<folder>/000000.png`` in the job's folder.

    Attributes
    ----------
    folder : str
        Folder in the job's folder and in the archive (``masks``, ``attached`` …).
    served_as : str
        Its name under ``/v1/jobs/{id}/frames/{index}/`` (``mask.png``).
    url_column : str or None
        The frame listing's column holding its URL (``mask_url``); None: not listed.
    counts_to_quota : bool
        Its bytes are counted to the key's ``quota_bytes_per_key`` as the frame ends.
    """

    folder: str
    served_as: str
    url_column: str | None = None
    counts_to_quota: bool = True

    def path(self, store: FrameStore, index: int) -> Path:
        """Where frame ``index``'s file lives in ``store``."""
        if not isinstance(index, int) or index < 0:
            raise ValueError("frame index must be a non-negative int")
        return store.root / self.folder / FRAME_FILE_FORMAT.format(index)


FileOut = tuple[FrameFile, bytes]
"""A file to write for a frame and its contents."""


@dataclass
class Frame:
    """One frame's renders, handed to each active kind's :meth:`TruthKind.finish` in turn.

    Attributes
    ----------
    index : int
        The frame's index in the job's plan.
    passes : dict
        The frame passes (:class:`shadowgt.scene.Pass` → render at canvas resolution): exact-mask
        passes are uint8 0/1 a channel, image passes linear light.
    supersampled : dict
        The frame passes a kind asked for with ``supersample`` > 1, at their sub-samples (``passes``
        holds their centre sub-samples, at canvas resolution).
    extras : dict
        Each kind's :meth:`TruthKind.collect` value for this frame, by kind name.
    cast_shadow : ndarray of bool or None
        The frame's cast-shadow mask at canvas resolution (before any warp), left by the
        cast-shadow kind for the kinds after it.
    columns : dict
        Frame-table columns the kinds fill (fields of :class:`shadowgt.pipeline.FrameResult`,
        ``shadow_pixels``).
    """

    index: int
    passes: dict[Pass, np.ndarray] = field(default_factory=dict)
    supersampled: dict[Pass, np.ndarray] = field(default_factory=dict)
    extras: dict[str, Any] = field(default_factory=dict)
    cast_shadow: np.ndarray | None = None
    columns: dict[str, Any] = field(default_factory=dict)


class TruthKind(ABC):
    """One kind of truth, bound to one job's renderer (:class:`shadowgt.passes.RenderJob`).

    Parameters
    ----------
    job : RenderJob
        The job's request, plan, store, scene and pass renderers.
    options : mapping, optional
        The renderer's knobs for kinds (``images_method``); each kind reads its own.

    Notes
    -----
    Every kind of the registry is bound to every renderer (binding is cheap: anything
    costly is done on first use); only the active ones render and write.
    """

    name: ClassVar[str]
    """Short name (``cast``, ``images`` …): the key of its :attr:`Frame.extras`."""
    files: ClassVar[tuple[FrameFile, ...]] = ()
    """Its per-frame files, in the archive's order."""
    job_files: ClassVar[tuple[str, ...]] = ()
    """Its per-job files, names in the job's folder (and the archive), written by :meth:`write_job_files`."""
    marks_done: ClassVar[bool] = False
    """Its files are written last: their presence marks a finished frame (the cast-shadow mask)."""
    asks_sun_passes: ClassVar[bool] = False
    """It renders sun passes (:meth:`sun_passes`) for each batch."""

    def __init__(self, job: RenderJob, options: Mapping[str, Any] | None = None):
        self.job = job
        self.options = dict(options or {})

    @classmethod
    @abstractmethod
    def active(cls, output: Output) -> bool:
        """Whether a request with this ``output`` block asks for this kind."""

    @classmethod
    def active_for(cls, request: JobRequest) -> bool:
        """Whether the whole request asks for this kind: :meth:`active` of its ``output`` block, unless
        the kind depends on more of it (footage overlays: a ``time`` timed by footage)."""
        return cls.active(request.output)

    def frame_passes(self) -> list[FramePass]:
        """The passes it needs a frame, under each frame's sun (the same for every batch of the job)."""
        return []

    def warm_up(self) -> Callable[[], None] | None:
        """Something to render beside the job's first batches (a static pass), or None."""
        return None

    def sun_passes(self, indices: list[int]) -> SunPasses:
        """Its sun passes for the batch of frames ``indices`` (with :attr:`asks_sun_passes`); their ``sets``
        may be a generator, each set rendering while the next is worked out."""
        return SunPasses()

    def collect(self, indices: list[int], passes: SunPasses, masks: list[list[np.ndarray]]) -> dict[int, Any]:
        """A value a frame from its sun passes' cast-shadow masks (``masks[set][sun]``, canvas, bool)."""
        return {}

    @abstractmethod
    def finish(self, frame: Frame) -> list[FileOut]:
        """The files of a rendered frame (and its columns, into ``frame.columns``)."""

    @abstractmethod
    def night(self, index: int) -> list[FileOut]:
        """The files of frame ``index``, whose sun is at or below the horizon (nothing is rendered)."""

    def reuse(self, source: int, target: int) -> None:
        """Frame ``target`` reuses rendered frame ``source``: copy each of its files that ``source`` has."""
        store = self.job.store
        for f in self.files:
            src = f.path(store, source)
            try:
                data = src.read_bytes()
            except FileNotFoundError:
                continue
            except OSError as e:
                raise StorageError(f"cannot read {src.name}: {e.strerror or e}") from e
            atomic_write(f.path(store, target), data)

    def close(self) -> None:
        """Let go of what it holds open across frames (a footage decoder): the renderer calls it when its
        ``render`` ends."""

    @classmethod
    def write_job_files(cls, store: FrameStore, request: JobRequest, plan, done: list[int]) -> None:
        """Write :attr:`job_files` for a job whose frames ``done`` are rendered (``plan``: the whole job's)."""
