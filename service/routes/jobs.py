"""``/v1/jobs``: submit, follow, list, cancel and download jobs."""

from __future__ import annotations

import csv
import io
import json
from functools import lru_cache
from typing import Literal

from fastapi import APIRouter, Query, Response, status
from fastapi.responses import FileResponse, StreamingResponse

from service.auth import CallerDep, owned_job
from service.deps import DataDirDep, QueueDep, SettingsDep
from shadowgt.errors import JobNotFound
from shadowgt.models import JobRequest, RequestFieldError
from shadowgt.queue import JobState, new_job_id
from service.responses import field_error_response
from service.schemas import BAD_BODY, FrameWithAttached, JobAccepted, JobPublic, JobSummary
from shadowgt.store import FRAME_FILE_FORMAT, FileKind, iter_zip
from shadowgt.pipeline import FRAME_TABLE_COLUMNS, FrameStatus, attached_path
from shadowgt.plan import FramePlan, plan_frames
from shadowgt.timezones import request_warnings
from shadowgt.overlay import FOOTAGE_DIR, find_footage, overlay_path

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

NOT_FOUND = {404: {"description": "no job with that id (or frame with that index)"},
             401: {"description": "an API key is required (when the service has keys)"}}
UNAVAILABLE = {503: {"description": "Redis is unreachable; the reason is in the body"}}
INVALID = {**BAD_BODY,
           422: {"description": "the request is not valid: each error names its field or the limit"},
           413: {"description": "the request body is over max_body_bytes"},
           401: {"description": "an API key is required (when the service has keys)"}}

FILE_KINDS = {"mask.png": FileKind.mask, "image.png": FileKind.image, "shadowless.png": FileKind.shadowless}
ATTACHED_FILE = "attached.png"
ISTD_FOLDERS = {"A": FileKind.image, "B": FileKind.mask, "C": FileKind.shadowless}
"""ISTD (Wang et al. 2018): ``<split>_A`` shadow images, ``<split>_B`` shadow masks, ``<split>_C`` shadow-free images."""


@lru_cache(maxsize=32)
def _plan_for(job_id: str, request_json: str) -> FramePlan:
    return plan_frames(JobRequest.model_validate_json(request_json))


def plan_of(state: JobState) -> FramePlan:
    return _plan_for(state.id, json.dumps(state.request, sort_keys=True))


@router.post(
    "",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=JobAccepted,
    responses={**INVALID, **UNAVAILABLE, 202: {"description": "accepted; follow status_url",
                                               "headers": {"Location": {"description": "the job's status URL",
                                                                        "schema": {"type": "string"}}}}},
)
def create_job(job: JobRequest, response: Response, queue: QueueDep, data: DataDirDep, owner: CallerDep,
               settings: SettingsDep) -> JobAccepted:
    """Validate a job request, plan its frames and enqueue them."""

    try:
        plan = plan_frames(job)
    except RequestFieldError as e:
        raise field_error_response(e)
    active = queue.active_jobs(owner)
    if active >= settings.max_active_jobs_per_key:
        raise field_error_response(RequestFieldError(
            (), f"{active} jobs are queued or running for this key; max_active_jobs_per_key is "
                f"{settings.max_active_jobs_per_key}: wait for one to end or cancel one"))
    job_id = new_job_id()
    request_json = job.model_dump(mode="json")
    data.job_store(job_id).write_request(request_json)
    warnings = request_warnings(job)
    queue.create(job_id, request_json, len(plan), owner=owner, warnings=warnings)
    url = f"/v1/jobs/{job_id}"
    response.headers["Location"] = url
    return JobAccepted(id=job_id, status_url=url, warnings=warnings)


@router.get("", response_model=list[JobSummary], responses=UNAVAILABLE)
def list_jobs(queue: QueueDep, owner: CallerDep, limit: int = 50) -> list[JobSummary]:
    """Recent jobs (of this key), newest first."""
    limit = max(1, min(limit, 500))
    return [JobSummary(**{k: v for k, v in s.public().items() if k not in ("request", "error", "warnings")})
            for s in queue.recent(limit, owner=owner)]


@router.get("/{job_id}", response_model=JobPublic, responses={**NOT_FOUND, **UNAVAILABLE})
def get_job(job_id: str, queue: QueueDep, owner: CallerDep) -> JobPublic:
    """A job's status, counters and request."""
    return JobPublic(**owned_job(queue, job_id, owner).public())


@router.delete("/{job_id}", response_model=JobPublic, responses={**NOT_FOUND, **UNAVAILABLE})
def cancel_job(job_id: str, queue: QueueDep, owner: CallerDep) -> JobPublic:
    """Cancel: no further frames are rendered; what is done stays downloadable."""
    owned_job(queue, job_id, owner)
    return JobPublic(**queue.cancel(job_id).public())


def frame_rows(state: JobState, queue) -> list[dict]:
    plan = plan_of(state)
    results = queue.frame_results(state.id)
    images = bool(state.request.get("output", {}).get("images", True))
    attached = bool(state.request.get("output", {}).get("attached_shadow_mask", False))
    base = f"/v1/jobs/{state.id}/frames"
    rows = []
    for i in range(len(plan)):
        row = plan.row(i)
        st, px, err, reused = results.get(i, (FrameStatus.pending.value, 0, "", None))
        done = st == FrameStatus.done.value
        row.update(
            shadow_pixels=px,
            status=st,
            error=err,
            reused_from=reused,
            mask_url=f"{base}/{i}/mask.png" if done else None,
            image_url=f"{base}/{i}/image.png" if done and images else None,
            shadowless_url=f"{base}/{i}/shadowless.png" if done and images else None,
            attached_url=f"{base}/{i}/attached.png" if done and attached else None,
        )
        rows.append(row)
    return rows


@router.get("/{job_id}/frames", response_model=list[FrameWithAttached], responses={**NOT_FOUND, **UNAVAILABLE})
def list_frames(job_id: str, queue: QueueDep, owner: CallerDep) -> list[dict]:
    """The frame table: one entry a frame, with its sun, status and file URLs."""
    return frame_rows(owned_job(queue, job_id, owner), queue)


@router.get(
    "/{job_id}/frames/{index}/{name}",
    response_class=FileResponse,
    responses={**NOT_FOUND, **UNAVAILABLE, 200: {"content": {"image/png": {}}, "description": "the PNG"}},
)
def frame_file(job_id: str, index: int, name: str, queue: QueueDep, data: DataDirDep, owner: CallerDep):
    """A frame's ``mask.png``, ``image.png`` or ``shadowless.png``; ``attached.png`` (the self-shadow
    mask) when the job asked for ``output.attached_shadow_mask``."""
    owned_job(queue, job_id, owner)
    kind = FILE_KINDS.get(name)
    if (kind is None and name != ATTACHED_FILE) or index < 0:
        raise JobNotFound(f"no file {name!r}")
    store = data.job_store(job_id)
    path = attached_path(store, index) if kind is None else store.frame_path(kind, index)
    if not path.is_file():
        raise JobNotFound("frame file not rendered")
    return FileResponse(path, media_type="image/png")


@router.get(
    "/{job_id}/archive.zip",
    response_class=StreamingResponse,
    responses={**NOT_FOUND, **UNAVAILABLE,
               200: {"content": {"application/zip": {}},
                     "description": "the sequence. layout=default: masks/, images/, shadowless/ (and attached/ when "
                                    "asked for), frames.csv, request.json. layout=istd: train_A/ (images with shadows), "
                                    "train_B/ (masks), train_C/ (shadow-free images), frames.csv, request.json; "
                                    "split=test names them test_A/, test_B/, test_C/"},
               422: {"description": "layout=istd for a job without images (output.images false), or an unknown "
                                    "layout or split"}},
)
def archive(job_id: str, queue: QueueDep, data: DataDirDep, owner: CallerDep,
            layout: Literal["default", "istd"] = Query(
                "default", description="default: the contract's folders; istd: the ISTD data set's folders"),
            split: Literal["train", "test"] = Query(
                "train", description="layout=istd: the folders' prefix (train_A… or test_A…)")):
    """The whole sequence as a zip, streamed while it is written."""
    state = owned_job(queue, job_id, owner)
    output = state.request.get("output", {})
    if layout == "istd" and not output.get("images", True):
        from fastapi import HTTPException

        raise HTTPException(status_code=422, detail=[{
            "type": "value_error", "loc": ["query", "layout"],
            "msg": "the ISTD layout needs the shadow and shadow-free images; this job was submitted with "
                   "output.images false"}])
    rows = frame_rows(state, queue)
    store = data.job_store(job_id)
    if layout == "istd":
        folders = [(f"{split}_{letter}", kind) for letter, kind in ISTD_FOLDERS.items()]
    else:
        folders = [(kind.value, kind) for kind in (FileKind.mask, FileKind.image, FileKind.shadowless)]
    with_attached = layout == "default" and bool(output.get("attached_shadow_mask", False))
    with_footage = layout == "default" and (store.root / FOOTAGE_DIR).is_dir()

    def members():
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=FRAME_TABLE_COLUMNS, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow(r)
        yield "frames.csv", buf.getvalue().encode()
        yield "request.json", json.dumps(state.request, indent=2).encode()
        for r in rows:
            if r["status"] != FrameStatus.done.value:
                continue
            i = r["index"]
            name = FRAME_FILE_FORMAT.format(i)
            for folder, kind in folders:
                yield f"{folder}/{name}", store.frame_path(kind, i)
            if with_attached:
                yield f"attached/{name}", attached_path(store, i)
            footage = find_footage(store.root, i) if with_footage else None
            if footage is not None:
                yield f"footage/{footage.name}", footage
                yield f"overlays/{name}", overlay_path(store.root, i)

    return StreamingResponse(
        iter_zip(members()),
        media_type="application/zip",
        headers={"Content-Disposition": f'attachment; filename="shadowgt-{job_id}{"-istd" if layout == "istd" else ""}.zip"'},
    )
