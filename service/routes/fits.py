"""``/v1/fits``: register a request's scene to labelled frames (``shadowgt.fit``), as a queued task.

``POST`` (JSON, :class:`~service.schemas.FitCreate`) checks everything cheap
and answers ``422`` naming the field: the request (and its assets), each
label's instant (sun above the horizon at the request's place) and its mask
(an image asset of this key, the camera's size; polygons and LabelMe shapes
rasterised), the labels' pixels (binary, some shadow in a fitted label: decoded
in a bounded child process, never in the API's), the free parameters (a number
the request holds, bounds around its value, a valid request at each bound),
the holdout and ``max_renders`` (at most ``max_fit_renders``). It then stores
the body under ``SHADOWGT_DATA_DIR/fits/<id>/`` (counted to the key's quota;
507 over it or on a nearly full disk) and queues the fit on the
analysis queue (``worker/fits.py``); ``202`` with the status URL. A key may
have ``max_active_fits_per_key`` fits queued or running (429 beyond).

``GET /v1/fits/{id}`` answers ``{status, progress, error, errors, result}``;
``DELETE`` cancels a queued or running fit; ``GET /v1/fits/{id}/plot.png`` is
the before/after plot once finished. A fit and its files expire with the
other tasks (a week).
"""

from __future__ import annotations

import json
from typing import Annotated

from fastapi import APIRouter, Response, status
from fastapi.responses import FileResponse
from starlette.concurrency import run_in_threadpool

from service.auth import CallerDep
from service.body import body_schema, json_body
from service.deps import DataDirDep, QueueDep, SettingsDep
from service.responses import field_error_response
from service.schemas import BAD_BODY, FitCreate, FitStatus, TaskAccepted
from shadowgt.assets import AssetNotFound, AssetStore, is_asset_id
from shadowgt.errors import FitError, JobNotFound
from shadowgt.fit.labels import check_label_pixels_bounded
from shadowgt.footage.reference import footage_for
from shadowgt.footage.store import FootageStore
from shadowgt.request import RequestFieldError, check_assets
from shadowgt.quota import check_room, writing
from shadowgt.task import PARAMS_FILE, TaskKind, TaskStore

router = APIRouter(prefix="/v1/fits", tags=["fits"])
KIND = TaskKind.fit
PLOT_FILE = "plot.png"
FIT_JOB_TIMEOUT_S = 4 * 3600
"""RQ's limit for one fit."""

FitBody = Annotated[FitCreate, json_body(FitCreate)]

NOT_FOUND = {404: {"description": "no fit with that id (or it expired, or is another key's)"},
             401: {"description": "an API key is required (when the service has keys)"}}
UNAVAILABLE = {503: {"description": "Redis or the data directory is unavailable"}}
RESPONSES = {
    **BAD_BODY, **UNAVAILABLE,
    401: {"description": "an API key is required (when the service has keys)"},
    413: {"description": "the body is over max_body_bytes"},
    507: {"description": "storage refused: the key's byte quota is used up (`loc` names `quota_bytes_per_key`) or "
                         "the data directory is nearly full (`data_dir`)"},
    422: {"description": "the body is not valid; the error names the field: the request or one of its assets; a "
                         "label's time (the sun below the horizon) or footage_frame; its mask (no such image asset, "
                         "the wrong size, not binary) or polygons; no cast shadow in any fitted label; a free "
                         "parameter the request does not have, bounds that exclude its value or make the request "
                         "invalid; a holdout index; max_renders over max_fit_renders"},
    429: {"description": "this key has max_active_fits_per_key fits queued or running"},
}


def _invalid(e: FitError | RequestFieldError):
    return field_error_response(RequestFieldError(tuple(e.loc), e.msg))


def asset_source(data_root, owner: str, width_px: int, height_px: int):
    """How a label's ``mask`` (an asset id) becomes a file: this key's image asset of the camera's size."""
    store = AssetStore.in_data_dir(data_root)

    def source(asset_id: str, loc: tuple):
        if not is_asset_id(asset_id):
            raise FitError(loc, "must be an asset id (64 hex digits) from POST /v1/assets")
        try:
            info = store.get(asset_id, owner)
        except AssetNotFound:
            raise FitError(loc, "no such asset (upload the mask with POST /v1/assets first)") from None
        if info.kind != "image":
            raise FitError(loc, f"asset {asset_id[:12]}… is a {info.kind}, not an image")
        if (info.width_px, info.height_px) != (width_px, height_px):
            raise FitError(loc, f"the image is {info.width_px}×{info.height_px} px; the camera is {width_px}×"
                                f"{height_px} px (a label is a frame of that camera)")
        return store.data_path(asset_id, owner)

    return source


def check_fit(body: FitCreate, data_root, owner: str, max_fit_renders: int, footage_store=None) -> dict:
    """Every check of a fit but its labels' pixels; the params the worker runs (raises FitError).

    A footage-timed request's footage is looked up in ``footage_store`` for ``owner`` (another key's
    is no such footage), and its frames' times place the labels given by ``footage_frame``."""
    from shadowgt.fit import check_daylight, check_max_renders, label_instants
    from shadowgt.fit.labels import Label
    from shadowgt.fit.parameters import ParameterSpace

    request = body.request
    try:
        check_assets(request, AssetStore.in_data_dir(data_root), owner)
        ref = footage_for(request, footage_store, owner) if footage_store is not None else None
    except RequestFieldError as e:
        raise FitError(("request", *e.loc), e.msg) from None
    footage = ref.info if ref is not None else None
    cam = request.camera
    specs = [lab.model_dump(exclude_none=True) for lab in body.labels]
    source = asset_source(data_root, owner, cam.width_px, cam.height_px)
    for k, spec in enumerate(specs):
        for key in ("mask", "ignore"):
            if key in spec:
                source(spec[key], ("labels", k, key))
    space = ParameterSpace(request, body.free)
    # The instants need no pixels: placeholder masks stand in for the labels here.
    import numpy as np

    from shadowgt.fit.labels import _label_time

    stand_ins = [Label(mask=np.zeros((1, 1), bool), time=_label_time(s["time"], ("labels", k, "time"))
                       if "time" in s else None, footage_frame=s.get("footage_frame")) for k, s in enumerate(specs)]
    check_daylight(request, stand_ins, label_instants(request, stand_ins, footage))
    for j, k in enumerate(body.holdout):
        if not 0 <= k < len(specs):
            raise FitError(("holdout", j), f"must be a label's index, from 0 to {len(specs) - 1}")
    max_renders = check_max_renders(body.max_renders, len(space), max_fit_renders)
    return {"request": request.model_dump(mode="json"), "labels": specs, "free": body.free, "holdout": body.holdout,
            "max_renders": max_renders, "method": body.method, "owner": owner}


@router.post("", status_code=status.HTTP_202_ACCEPTED, response_model=TaskAccepted, responses=RESPONSES,
             openapi_extra=body_schema(FitCreate))
async def create_fit(body: FitBody, response: Response, owner: CallerDep, queue: QueueDep, data: DataDirDep,
                     settings: SettingsDep) -> TaskAccepted:
    """Queue a fit of the request's free parameters to the labelled frames (``shadowgt.fit``).

    Answers ``202`` with the status URL; the result there holds the fitted request (post it to
    ``/v1/jobs``), each parameter with its uncertainty, each label scored before and after, the
    overall scores of the fitted and the held-out labels, and the plot's URL.
    """
    try:
        params = await run_in_threadpool(check_fit, body, data.root, owner, settings.max_fit_renders,
                                         FootageStore(queue.redis, data.root))
        cam = body.request.camera
        source = asset_source(data.root, owner, cam.width_px, cam.height_px)
        paths = {(k, key): source(spec[key], ("labels", k, key)) for k, spec in enumerate(params["labels"])
                 for key in ("mask", "ignore") if key in spec}
        await run_in_threadpool(check_label_pixels_bounded, params["labels"], body.holdout, paths, cam.width_px,
                                cam.height_px)
    except FitError as e:
        raise _invalid(e) from None
    blob = json.dumps(params).encode()
    await run_in_threadpool(check_room, queue.redis, owner, data.root, quota_bytes=settings.quota_bytes_per_key,
                            min_free_disk_bytes=settings.min_free_disk_bytes, incoming_bytes=len(blob),
                            what="this fit's labels and request")
    tasks = TaskStore(queue.redis, data.root)
    fit_id = tasks.reserve(KIND, owner, settings.max_active_fits_per_key, "max_active_fits_per_key")

    def store() -> None:
        folder = tasks.folder(KIND, fit_id)
        with writing("the fit's labels and request"):
            folder.mkdir(parents=True, exist_ok=True)
            (folder / PARAMS_FILE).write_bytes(blob)
            tasks.charge(KIND, fit_id, owner)

    try:
        await run_in_threadpool(store)
        tasks.enqueue(KIND, fit_id, job_timeout_s=FIT_JOB_TIMEOUT_S)
    except BaseException:
        tasks.discard(KIND, fit_id, owner)
        raise
    url = f"/v1/fits/{fit_id}"
    response.headers["Location"] = url
    return TaskAccepted(id=fit_id, status_url=url)


@router.get("/{fit_id}", response_model=FitStatus, responses={**NOT_FOUND, **UNAVAILABLE})
def get_fit(fit_id: str, queue: QueueDep, data: DataDirDep, owner: CallerDep) -> dict:
    """A fit's status (queued, running, finished, failed, canceled), its progress and, once finished, its result."""
    return TaskStore(queue.redis, data.root).get(KIND, fit_id, owner)


@router.delete("/{fit_id}", response_model=FitStatus, responses={**NOT_FOUND, **UNAVAILABLE})
def cancel_fit(fit_id: str, queue: QueueDep, data: DataDirDep, owner: CallerDep) -> dict:
    """Cancel a queued or running fit (its worker stops within seconds); an ended fit is left as it is."""
    tasks = TaskStore(queue.redis, data.root)
    tasks.cancel(KIND, fit_id, owner)
    return tasks.get(KIND, fit_id, owner)


@router.get("/{fit_id}/plot.png", response_class=FileResponse,
            responses={**NOT_FOUND, **UNAVAILABLE, 200: {"content": {"image/png": {}},
                                                         "description": "precision and recall per label, before "
                                                                        "and after the fit"}})
def fit_plot(fit_id: str, queue: QueueDep, data: DataDirDep, owner: CallerDep):
    """The fit's plot (like the paper's Fig. 10, before and after), once it has finished."""
    tasks = TaskStore(queue.redis, data.root)
    if tasks.get(KIND, fit_id, owner)["status"] != "finished":
        raise JobNotFound("the fit has not finished")
    path = tasks.folder(KIND, fit_id) / PLOT_FILE
    if not path.is_file():
        raise JobNotFound("no plot")
    return FileResponse(path, media_type="image/png")
