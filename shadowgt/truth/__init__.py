"""Kinds of truth: one module a kind, and the one registry of them (:data:`KINDS`).

Each kind (:class:`shadowgt.truth.base.TruthKind`) says from the request
whether a job asks for it, which POV-Ray passes it needs for a batch, and what
files and frame-table columns it makes from their results
(``docs/design-truth.md`` tells how to add one). The pipeline
(:mod:`shadowgt.pipeline`) and the callers that store, serve and archive the
files (the worker, the HTTP routes) know them only through this registry.

* :class:`CastShadow` (always): ``masks/``;
* :class:`Images` (``output.images``): ``images/``, ``shadowless/``;
* :class:`AttachedShadow` (``output.attached_shadow_mask``): ``attached/``;
* :class:`Penumbra` (``output.penumbra``): ``penumbra/``;
* :class:`Instances` (``output.instances``): ``objects/``, ``shadows/``, and per job
  ``annotations.json`` and ``instances.csv``;
* :class:`FootageOverlay` (a ``time`` timed by footage): ``footage/`` (JPEG), ``overlays/``.
"""

from __future__ import annotations

from typing import Any, Iterator, Mapping

from shadowgt.request import JobRequest, Output
from shadowgt.store import FrameStore
from shadowgt.truth.attached import AttachedShadow
from shadowgt.truth.base import FileOut, Frame, FrameFile, TruthKind
from shadowgt.truth.cast import CastShadow
from shadowgt.truth.images import Images
from shadowgt.truth.instances import Instances
from shadowgt.truth.overlay import FootageOverlay
from shadowgt.truth.penumbra import Penumbra

__all__ = ["KINDS", "AttachedShadow", "CastShadow", "FileOut", "FootageOverlay", "Frame", "FrameFile", "Images",
           "Instances", "Penumbra", "TruthKind", "active_kinds", "frame_files", "served_file", "write_job_files"]

KINDS: tuple[type[TruthKind], ...] = (CastShadow, Images, AttachedShadow, Penumbra, Instances, FootageOverlay)
"""Every kind of truth, in the order frames are finished and files listed (the archive's, the frame
listing's URL columns). The cast-shadow mask comes first: the kinds after it read its mask."""


def output_of(output: Output | Mapping[str, Any] | None) -> Output:
    """A request's ``output`` block as the model: as it is, or validated from its stored JSON."""
    return output if isinstance(output, Output) else Output.model_validate(output or {})


def active_kinds(output: Output | Mapping[str, Any] | None) -> list[type[TruthKind]]:
    """The kinds a request with this ``output`` block (model or stored JSON) asks for, in registry order."""
    out = output_of(output)
    return [k for k in KINDS if k.active(out)]


def frame_files(output: Output | Mapping[str, Any] | None = None) -> Iterator[FrameFile]:
    """The per-frame files of every kind (or of the kinds ``output`` asks for), in registry order."""
    for kind in (KINDS if output is None else active_kinds(output)):
        yield from kind.files


def served_file(name: str) -> FrameFile | None:
    """The per-frame file served as ``/v1/jobs/{id}/frames/{index}/<name>`` (``mask.png`` …), or None."""
    return next((f for f in frame_files() if f.served_as == name), None)


def write_job_files(store: FrameStore, request: JobRequest, plan, done: list[int]) -> None:
    """Each active kind's per-job files, for a job whose frames ``done`` are rendered (``plan``: the whole job's)."""
    for kind in active_kinds(request.output):
        kind.write_job_files(store, request, plan, done)
