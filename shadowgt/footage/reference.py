"""The footage a footage-timed request refers to (``time: {"footage": ...}``), found and checked.

On the API ``time.footage`` is the id ``POST /v1/footage`` gave, looked up for the caller's key
(:func:`footage_for`); in :func:`shadowgt.render` and ``shadowgt render`` it may also be a file
path, probed where it is (:func:`local_footage`). Either way the job's camera must have the
footage's size: the truth is rendered in the footage's own pixel grid.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from shadowgt.errors import FootageError
from shadowgt.footage.info import FootageInfo
from shadowgt.request.base import RequestFieldError
from shadowgt.request.time import TimeFootage


@dataclass(frozen=True)
class FootageRef:
    """A request's footage: its probe and its file.

    Attributes
    ----------
    info : FootageInfo
    source : pathlib.Path
        The video or stills zip (or folder) to decode frames from.
    footage_id : str or None
        Its id in a data directory's footage store; None for a file probed where it is.
    """

    info: FootageInfo
    source: Path
    footage_id: str | None = None


def check_camera(request, info: FootageInfo) -> None:
    """The request's camera has the footage's size, else a :class:`RequestFieldError` naming
    ``camera.width_px`` (or ``camera.height_px``)."""
    cam = request.camera
    for name, want in (("width_px", info.width_px), ("height_px", info.height_px)):
        if getattr(cam, name) != want:
            raise RequestFieldError(("camera", name), (
                f"the footage is {info.width_px}×{info.height_px} px; a footage-timed job's camera must have its "
                f"size (camera.width_px {info.width_px}, camera.height_px {info.height_px}; scale the intrinsics "
                "with them)"))


def footage_for(request, store, owner: str, *, camera: bool = True) -> FootageRef | None:
    """The footage of a footage-timed request in ``store`` (a :class:`~shadowgt.footage.store.FootageStore`),
    for ``owner``; None for a request timed otherwise.

    Raises
    ------
    RequestFieldError
        Naming ``time.footage`` (no such footage for this key) or, with ``camera``, ``camera.width_px``
        or ``camera.height_px`` (:func:`check_camera`).
    """
    from shadowgt.footage.store import FootageNotFound

    time = request.time
    if not isinstance(time, TimeFootage):
        return None
    try:
        info = store.info(time.footage, owner)
    except FootageNotFound:
        raise RequestFieldError(("time", "footage"), "no such footage (upload it with POST /v1/footage first, and "
                                                     "give the id it answered)") from None
    if camera:
        check_camera(request, info)
    return FootageRef(info, store.source(time.footage), time.footage)


def local_footage(request, *, data_dir: Path | str | None = None, camera: bool = True,
                  probe_options: dict | None = None) -> FootageRef | None:
    """The footage of a footage-timed request in Python or the CLI: a file path, probed here (with
    ``probe_options``: :func:`shadowgt.footage.probe`'s ``start``, ``speedup``, ``interval_s``,
    ``timezone``); or a footage id stored in ``data_dir`` (default ``SHADOWGT_DATA_DIR``). None for a
    request timed otherwise.

    Raises
    ------
    RequestFieldError
        Naming ``time.footage`` (no such file or footage; a footage that cannot be probed, with the
        probe's reason) or the camera's size (:func:`check_camera`).
    """
    time = request.time
    if not isinstance(time, TimeFootage):
        return None
    from shadowgt.footage.probe import probe
    from shadowgt.footage.store import FOOTAGE_ROOT, SOURCE_FILE, is_footage_id, load_info

    path = Path(time.footage).expanduser()
    if path.exists():
        try:
            ref = FootageRef(probe(path, **(probe_options or {})), path)
        except FootageError as e:
            raise RequestFieldError(("time", "footage"), f"{path}: {e}") from None
    elif is_footage_id(time.footage):
        if data_dir is None:
            from shadowgt.settings import get_settings

            data_dir = get_settings().data_dir
        folder = Path(data_dir) / FOOTAGE_ROOT / time.footage
        if not folder.is_dir():
            raise RequestFieldError(("time", "footage"), f"no footage {time.footage} in {Path(data_dir)} and no "
                                                         "such file")
        ref = FootageRef(load_info(folder), folder / SOURCE_FILE, time.footage)
    else:
        raise RequestFieldError(("time", "footage"), f"no such file: {str(path)[:200]}")
    if camera:
        check_camera(request, ref.info)
    return ref
