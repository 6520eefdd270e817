"""The Python API: plan, render and score shadow ground truth from a notebook.

These functions do what the ``shadowgt`` command line does, without a shell:
:func:`sun_table` is ``shadowgt sun``, :func:`render` is ``shadowgt render``
and :func:`evaluate` is ``shadowgt evaluate``. They run in the calling process
(POV-Ray in child processes); nothing needs Redis or the HTTP service.

References
----------
.. [1] Isaza, C., Salas, J. and Raducanu, B. (2013). Rendering ground truth
   data sets to detect shadows cast by static objects in outdoors.
   Multimedia Tools and Applications.
.. [2] Reda, I. and Andreas, A. (2004). Solar position algorithm for solar
   radiation applications. Solar Energy 76(5), 577-589.
"""

from __future__ import annotations

import json
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import pandas as pd

from shadowgt.request import JobRequest

__all__ = ["RenderResult", "Evaluation", "as_request", "sun_table", "render", "evaluate"]


def as_request(request: JobRequest | Mapping[str, Any] | str | Path) -> JobRequest:
    """A validated :class:`~shadowgt.request.JobRequest` from a model, a dict or a JSON file.

    Parameters
    ----------
    request : JobRequest, dict, str or pathlib.Path
        A request already validated, the request as a dict (the JSON of
        ``POST /v1/jobs``), or the path of a request JSON file. A ``mesh``
        object's ``asset`` may be an asset id (from ``SHADOWGT_DATA_DIR``'s
        store) or a mesh file's path, relative to the request file (to the
        working directory for a dict).

    Returns
    -------
    JobRequest

    Raises
    ------
    pydantic.ValidationError
        When the request breaks a rule; each error names its field.
    """
    if isinstance(request, JobRequest):
        return request
    base = Path.cwd()
    if isinstance(request, (str, Path)):
        base = Path(request).resolve().parent
        request = json.loads(Path(request).read_text(encoding="utf-8"))
    # A mesh object's asset may be a file path, relative to the request file (a dict: to the
    # working directory); the HTTP API takes asset ids only.
    from shadowgt.assets import path_mesh_loader

    return JobRequest.model_validate(request, context={"mesh_loader": path_mesh_loader(base)})


def sun_table(request: JobRequest | Mapping[str, Any] | str | Path, *, footage_options: dict | None = None
              ) -> pd.DataFrame:
    """The planned frames and the sun at each: the planning columns of ``frames.csv``.

    Frames are planned in UTC from the request's time range, daily window and
    minimum elevation; the sun is located with NREL's SPA [2]_ (through pvlib)
    at the request's place, with its pressure and temperature for refraction.

    Parameters
    ----------
    request : JobRequest, dict, str or pathlib.Path
        The job request (see :func:`as_request`).
    footage_options : dict, optional
        How a footage-timed request's file is probed (:func:`shadowgt.footage.probe`'s
        ``start``, ``speedup``, ``interval_s``, ``timezone``).

    Returns
    -------
    pandas.DataFrame
        One row a frame, indexed from 0 like the masks' file names, with columns
        ``time_utc`` and ``time_local`` (ISO 8601 text), ``sun_azimuth_deg``
        (degrees east of geographic north), ``sun_elevation_deg`` (geometric,
        degrees above the horizon), ``sun_apparent_elevation_deg`` (with
        refraction; this one lights the scene), ``magnetic_declination_deg``
        (WMM, degrees east of true north) and ``sun_azimuth_scene_deg`` (the
        azimuth measured from the scene's +y axis, which is magnetic north
        when ``scene.north`` is ``"magnetic"``).

    Raises
    ------
    pydantic.ValidationError, shadowgt.request.RequestFieldError
        When the request is not valid or cannot be planned.

    Notes
    -----
    A footage-timed request's ``time.footage`` may be a video's or a stills zip's path: it is
    probed here, and the table gains ``footage_frame`` and ``footage_time_utc``.
    """
    from shadowgt.footage.reference import local_footage
    from shadowgt.plan import SUN_COLUMNS, plan_frames

    request = as_request(request)
    footage = local_footage(request, camera=False, probe_options=footage_options)
    plan = plan_frames(request, footage=footage and footage.info)
    rows = [plan.row(i) for i in range(len(plan))]
    return _frame(rows, SUN_COLUMNS)


def _frame(rows: list[dict], columns: list[str]) -> pd.DataFrame:
    df = pd.DataFrame(rows, columns=columns)
    return df.set_index("index", drop=True) if "index" in df.columns else df


@dataclass(frozen=True)
class RenderResult:
    """What :func:`render` wrote.

    Attributes
    ----------
    out_dir : pathlib.Path
        The output folder: ``masks/``, ``images/``, ``shadowless/`` (as the
        request's ``output`` asks), ``frames.csv`` and ``request.json``.
    frames : pandas.DataFrame
        The frame table (``frames.csv``), indexed by frame index.
    """

    out_dir: Path
    frames: pd.DataFrame

    @property
    def failed(self) -> pd.DataFrame:
        """The frames that could not be rendered, with their ``error``."""
        return self.frames[self.frames["status"] == "failed"]

    def mask_path(self, index: int) -> Path:
        """The mask file of frame ``index`` (0-based)."""
        from shadowgt.store import FRAME_FILE_FORMAT

        return self.out_dir / "masks" / FRAME_FILE_FORMAT.format(index)


def render(request: JobRequest | Mapping[str, Any] | str | Path, out_dir: str | Path, *,
           progress: bool | Callable[[Any], None] = False, processes: int | None = None,
           footage_options: dict | None = None) -> RenderResult:
    """Render a request's whole sequence into ``out_dir``, as ``shadowgt render`` does.

    Parameters
    ----------
    request : JobRequest, dict, str or pathlib.Path
        The job request (see :func:`as_request`).
    out_dir : str or pathlib.Path
        Output folder; created when missing. Files already there with the same
        names are replaced.
    progress : bool or callable, default False
        True draws a progress bar on stderr; a callable is called with each
        frame's :class:`~shadowgt.pipeline.FrameResult` as it ends.
    processes : int, optional
        POV-Ray processes at once (default: ``SHADOWGT_RENDER_PROCESSES``).
    footage_options : dict, optional
        How a footage-timed request's file is probed: :func:`shadowgt.footage.probe`'s ``start``,
        ``speedup`` (a time-lapse video), ``interval_s``, ``timezone``.

    Returns
    -------
    RenderResult

    Raises
    ------
    pydantic.ValidationError, shadowgt.request.RequestFieldError
        When the request is not valid or cannot be planned (nothing is written).
    shadowgt.errors.StorageError
        When ``out_dir`` cannot be written.

    Notes
    -----
    A frame that fails to render is recorded in the frame table with status
    ``failed`` and its error; the others are still written (see
    :attr:`RenderResult.failed`).

    A footage-timed request (``time: {"footage": "cam.mp4", "every_s": 60}``) may name a file: it
    is probed here, the camera must have its size, and each frame also gets ``footage/000000.jpg``
    (the footage frame) and ``overlays/000000.png`` (the shadows over it), then ``overlay.mp4``.
    """
    from shadowgt.footage.reference import local_footage
    from shadowgt.pipeline import FrameStatus
    from shadowgt.plan import plan_frames

    request = as_request(request)
    footage = local_footage(request, probe_options=footage_options)
    plan = plan_frames(request, footage=footage and footage.info)
    if progress is True:
        from shadowgt.progress import Progress

        bar = Progress(len(plan))
        on_result = lambda r: bar.update(r.status is FrameStatus.failed)  # noqa: E731
    else:
        on_result = progress or None
    return render_plan(request, plan, out_dir, on_result=on_result, processes=processes, footage=footage)


def render_plan(request: JobRequest, plan, out_dir: str | Path, *, on_result: Callable[[Any], None] | None = None,
                processes: int | None = None, footage=None) -> RenderResult:
    """Render an already planned sequence (:func:`render` after planning; the CLI plans first to report errors).

    With ``footage`` (a :class:`~shadowgt.footage.reference.FootageRef`) and a footage-timed ``plan``,
    each frame's footage frame is decoded and its overlay written (:mod:`shadowgt.truth.overlay`), then
    ``overlay.mp4``."""
    from shadowgt.pipeline import FRAME_TABLE_COLUMNS, FrameRenderer, FrameStatus, frame_table_rows
    from shadowgt.povray import PovrayRunner
    from shadowgt.settings import get_settings
    from shadowgt.store import FrameStore
    from shadowgt.truth import write_job_files

    settings = get_settings()
    store = FrameStore(out_dir)
    store.write_request(request.model_dump(mode="json"))
    runner = PovrayRunner(povray=settings.povray, timeout_s=settings.povray_timeout_s)
    renderer = FrameRenderer(request, plan, store, runner=runner, processes=processes or settings.render_processes,
                             footage=footage)
    sky = _irradiance_meanwhile(plan)
    results = renderer.render(range(len(plan)), on_result=on_result)
    sky.join()
    rows = frame_table_rows(plan, {r.index: r for r in results})
    store.write_frames_csv(FRAME_TABLE_COLUMNS, rows)
    if footage is not None and plan.footage_frame is not None and len(plan):
        _footage_video(store, request, plan, footage)
    write_job_files(store, request, plan, [r.index for r in results if r.status is FrameStatus.done])
    return RenderResult(out_dir=Path(out_dir), frames=_frame(rows, FRAME_TABLE_COLUMNS))


def _footage_video(store, request: JobRequest, plan, footage) -> None:
    from shadowgt.footage.overlays import default_fps, write_overlay_video

    cam = request.camera
    write_overlay_video(store.root, len(plan), (cam.width_px, cam.height_px),
                        default_fps(footage.info.pts_s[plan.footage_frame]))


def _irradiance_meanwhile(plan) -> threading.Thread:
    """Compute the frame table's clear-sky columns while POV-Ray renders, not after: they need
    pvlib's clear-sky models, whose first import (scipy, h5py) is a second of a command line
    render. Only a warm-up: a failure here is met again, and raised, when the table is written."""

    def warm() -> None:
        try:
            if len(plan):
                plan.row(0)  # the models' import and the first block of frames (as the table reads them)
        except Exception:  # noqa: BLE001
            pass

    t = threading.Thread(target=warm, name="shadowgt-irradiance", daemon=True)
    t.start()
    return t


@dataclass(frozen=True)
class Evaluation:
    """Scores of predicted masks against ground truth (what ``shadowgt evaluate`` prints).

    Attributes
    ----------
    overall : dict
        ``frames``; the pixel counts ``tp``, ``fp``, ``fn``, ``tn`` summed over
        the set; and ``precision``, ``recall``, ``f_beta`` (β² = 0.3), ``iou``,
        ``accuracy`` (fractions) and ``ber``, ``shadow_error``,
        ``non_shadow_error`` (percent), computed from the summed counts.
        An undefined ratio (zero denominator) is None.
    frames : pandas.DataFrame
        The same counts and scores for each frame, indexed by file name.
    conventions : dict
        Threshold, β², units and formulas used.
    """

    overall: dict
    frames: pd.DataFrame
    conventions: dict = field(default_factory=dict)

    def summary(self) -> str:
        """The CLI's few lines of text."""
        from shadowgt.evaluation import format_summary

        return format_summary(self.as_dict())

    def as_dict(self) -> dict:
        """The JSON report of ``shadowgt evaluate --json`` (and ``POST /v1/jobs/{id}/evaluation``)."""
        frames = [{k: _plain(v) for k, v in row.items()} for row in self.frames.reset_index().to_dict("records")]
        return {"conventions": dict(self.conventions), "overall": dict(self.overall), "frames": frames}


def _plain(v):
    if v is None or (isinstance(v, float) and v != v):
        return None
    return v.item() if hasattr(v, "item") else v


def evaluate(truth_dir: str | Path, predicted_dir: str | Path, *, ignore_penumbra: bool = False) -> Evaluation:
    """Score the predicted masks in one folder against the ground truth in another.

    Same-named PNG masks are paired (a folder's ``masks/`` subfolder is used
    when it has one, as a :func:`render` output does); both are binarised at
    127.5 on the 8-bit scale (shadow above), and TP, FP, FN, TN are counted a
    frame and summed over the set, following the shadow-detection literature
    (BER as in Vicente et al. 2016).

    Parameters
    ----------
    truth_dir, predicted_dir : str or pathlib.Path
        Ground-truth and predicted mask folders.
    ignore_penumbra : bool, default False
        Leave out of every count the pixels the sun half-lights (a penumbra
        value strictly between 0 and 255 in the truth's ``penumbra/``, from a
        render with ``output.penumbra``); ``overall["ignored_pixels"]`` and
        each frame's say how many were.

    Returns
    -------
    Evaluation

    Raises
    ------
    shadowgt.evaluation.EvaluationError
        When a folder is missing or empty, a frame has no partner, or a mask
        has the wrong size or cannot be decoded; the message names the file.

    Examples
    --------
    >>> import tempfile, numpy as np
    >>> from PIL import Image
    >>> d = Path(tempfile.mkdtemp())
    >>> for sub, rows in (("t", [[255, 0], [0, 0]]), ("p", [[255, 255], [0, 0]])):
    ...     (d / sub).mkdir()
    ...     Image.fromarray(np.array(rows, np.uint8)).save(d / sub / "000000.png")
    >>> ev = evaluate(d / "t", d / "p")
    >>> ev.overall["tp"], ev.overall["fp"], ev.overall["iou"]
    (1, 1, 0.5)
    """
    from shadowgt.evaluation import evaluate as score
    from shadowgt.evaluation import pair_folders

    report = score(pair_folders(truth_dir, predicted_dir, ignore_penumbra=ignore_penumbra))
    frames = pd.DataFrame(report["frames"])
    if "name" in frames.columns:
        frames = frames.set_index("name")
    return Evaluation(overall=report["overall"], frames=frames, conventions=report["conventions"])
