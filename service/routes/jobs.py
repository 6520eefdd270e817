"""``/v1/jobs``: submit, follow, list, cancel and download jobs."""

from __future__ import annotations

import csv
import io
import json
import shutil
from typing import Iterator, Literal

from fastapi import APIRouter, HTTPException, Query, Response, status
from fastapi.responses import FileResponse, JSONResponse, StreamingResponse

from service.auth import CallerDep, owned_job
from service.body import JobBody, body_schema
from service.deps import DataDirDep, QueueDep, SettingsDep
from shadowgt import settings as cfg
from shadowgt import asset_claims
from shadowgt.assets import AssetStore, referenced_assets
from shadowgt.errors import JobNotFound
from shadowgt.request import JobRequest, Location, RequestFieldError, check_assets
from shadowgt.queue import ActiveJobLimit, JobQueue, JobState, new_job_id
from shadowgt.quota import check_room, writing
from service.responses import STORAGE, field_error_response
from service.schemas import BAD_BODY, FrameWithAttached, JobAccepted, JobPublic, JobSummary
from shadowgt.store import FRAME_FILE_FORMAT, DataDir, FileKind, iter_zip
from shadowgt import truth
from shadowgt.instances import ANNOTATIONS_JSON
from shadowgt.pipeline import FRAME_TABLE_COLUMNS, FrameStatus
from shadowgt.footage.reference import footage_for
from shadowgt.footage.store import FootageStore
from shadowgt.timeline import Timeline, planned_selection, table_rows, write_timeline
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

ISTD_FOLDERS = {"A": FileKind.image.value, "B": FileKind.mask.value, "C": FileKind.shadowless.value}
"""ISTD (Wang et al. 2018): ``<split>_A`` shadow images, ``<split>_B`` shadow masks, ``<split>_C`` shadow-free images."""


def owned_summary(queue: JobQueue, job_id: str, owner: str) -> JobState:
    """The job without its request, if it exists and belongs to ``owner``; else JobNotFound (404)."""
    state = queue.summary(job_id)
    if state.owner != owner:
        raise JobNotFound(job_id)
    return state


def timeline_of(queue: JobQueue, data: DataDir, job_id: str, meta: dict) -> Timeline:
    store = data.job_store(job_id)
    location = Location.model_validate(meta["location"])
    try:
        return Timeline(store, location, linke_turbidity=meta.get("linke_turbidity"))
    except FileNotFoundError:  # a job stored before timelines: plan it from its whole request
        return Timeline(store, location, JobRequest.model_validate(queue.get(job_id).request))


@router.post(
    "",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=JobAccepted,
    responses={**INVALID, **UNAVAILABLE, **STORAGE,
               202: {"description": "accepted; follow status_url",
                     "headers": {"Location": {"description": "the job's status URL", "schema": {"type": "string"}}}}},
    openapi_extra=body_schema(JobRequest),
)
def create_job(job: JobBody, response: Response, queue: QueueDep, data: DataDirDep, owner: CallerDep,
               settings: SettingsDep) -> JobAccepted:
    """Validate a job request, plan its frames and enqueue its first chunks (the rest are fed as chunks end)."""

    footage_store = FootageStore(queue.redis, data.root)
    try:
        check_assets(job, AssetStore.in_data_dir(data.root), owner)  # meshes and textures exist for this key
        footage = footage_for(job, footage_store, owner)  # a footage-timed job: this key's, the camera's size
        times = planned_selection(job, footage=footage and footage.info)
    except RequestFieldError as e:
        raise field_error_response(e)
    active = queue.active_jobs(owner)
    if active >= settings.max_active_jobs_per_key:
        raise field_error_response(RequestFieldError((), str(ActiveJobLimit(active, settings.max_active_jobs_per_key))))
    quota = settings.quota_bytes_per_key
    check_room(queue.redis, owner, data.root, quota_bytes=quota, min_free_disk_bytes=settings.min_free_disk_bytes,
               what="a job")
    job_id = new_job_id()
    request_json = job.model_dump(mode="json")
    store = data.job_store(job_id)
    try:
        with writing("the job's request"):
            store.write_request(request_json)
            write_timeline(store, times)
    except BaseException:
        shutil.rmtree(store.root, ignore_errors=True)
        raise
    warnings = request_warnings(job, times.times_utc[0].to_pydatetime() if len(times) else None)
    try:
        queue.create(job_id, request_json, len(times), owner=owner, max_active=settings.max_active_jobs_per_key,
                     quota_bytes=quota, retention_s=settings.retention_days * 86400, warnings=warnings)
    except ActiveJobLimit as e:  # another POST of this key took the last place meanwhile
        shutil.rmtree(store.root, ignore_errors=True)
        raise field_error_response(RequestFieldError((), str(e)))
    asset_claims.touch(queue.redis, owner, referenced_assets(job))  # their retention starts again
    if footage is not None:
        footage_store.use(footage.footage_id, job_id)  # kept while the job runs
    if settings.retention_days or settings.asset_retention_days:
        queue.schedule_sweep(settings.sweep_interval_s)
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
def cancel_job(job_id: str, queue: QueueDep, owner: CallerDep,
               purge: bool = Query(False, description="also remove the job's files and state: afterwards the job "
                                                      "answers 404 and its bytes no longer count to the key's quota")
               ) -> JobPublic:
    """Cancel: no further frames are rendered; what is done stays downloadable. With ``purge=true``
    the job is canceled, then its state is removed at once and its files by a worker soon after."""
    owned_job(queue, job_id, owner)
    state = queue.cancel(job_id)
    if purge:
        queue.purge_state(job_id)
        queue.remove_files_later(job_id)
    return JobPublic(**state.public())


DONE = FrameStatus.done.value
FRAME_PAGE_HEADERS = {"X-Total-Count": {"description": "frames in the job (the whole table's length)",
                                        "schema": {"type": "integer"}}}


def frame_pages(queue: JobQueue, data: DataDir, state: JobState, first: int, stop: int
                ) -> Iterator[list[dict]]:
    """The frame table from ``first`` to ``stop - 1``, a block of rows at a time (flat memory)."""
    meta = queue.meta(state.id)
    # Each kind's URL column: None where the job did not ask for the kind.
    active = set(truth.frame_files(meta.get("output")))
    timeline = timeline_of(queue, data, state.id, meta)
    if timeline.footage_timed:  # the footage overlays' kind asks for more than the output block
        active |= set(truth.FootageOverlay.files)
    urls = [(f.url_column, f.served_as, f in active) for f in truth.frame_files() if f.url_column]
    base = f"/v1/jobs/{state.id}/frames"
    for a, b in timeline.blocks(first, stop):
        fr = queue.frame_arrays(state.id, a, b)
        rows = table_rows(timeline.rows(a, b), fr.status, fr.shadow_pixels, fr.reused_from, fr.errors)
        for row in rows:
            i = row["index"]
            done = row["status"] == DONE
            row.update((column, f"{base}/{i}/{name}" if done and asked else None) for column, name, asked in urls)
        yield rows


def frame_rows(state: JobState, queue: JobQueue, data: DataDir) -> Iterator[dict]:
    for rows in frame_pages(queue, data, state, 0, state.frames_total):
        yield from rows


@router.get("/{job_id}/frames", response_model=list[FrameWithAttached],
            responses={**NOT_FOUND, **UNAVAILABLE, 200: {"headers": FRAME_PAGE_HEADERS}})
def list_frames(job_id: str, queue: QueueDep, data: DataDirDep, owner: CallerDep,
                offset: int = Query(0, ge=0, description="the first frame's index"),
                limit: int | None = Query(None, ge=1, le=cfg.MAX_FRAMES_PAGE,
                                          description=f"frames in the page (at most {cfg.MAX_FRAMES_PAGE}); "
                                                      "without it the whole table from offset is streamed")):
    """The frame table: one entry a frame, with its sun, status and file URLs. With ``limit``, that
    page only (still a list); the job's frame count is in ``X-Total-Count`` either way."""
    state = owned_summary(queue, job_id, owner)
    total = state.frames_total
    headers = {"X-Total-Count": str(total)}
    if limit is not None:
        rows = [r for page in frame_pages(queue, data, state, offset, offset + limit) for r in page]
        return JSONResponse(rows, headers=headers)

    def body() -> Iterator[bytes]:
        yield b"["
        sep = b""
        for rows in frame_pages(queue, data, state, offset, total):
            if rows:
                yield sep + json.dumps(rows, separators=(",", ":")).encode()[1:-1]
                sep = b","
        yield b"]"

    return StreamingResponse(body(), media_type="application/json", headers=headers)


@router.get(
    "/{job_id}/frames/{index}/{name}",
    response_class=FileResponse,
    responses={**NOT_FOUND, **UNAVAILABLE, 200: {"content": {"image/png": {}, "image/jpeg": {}},
                                                  "description": "the PNG (footage.jpg: a JPEG)"}},
)
def frame_file(job_id: str, index: int, name: str, queue: QueueDep, data: DataDirDep, owner: CallerDep):
    """A frame's ``mask.png``, ``image.png`` or ``shadowless.png``; ``attached.png`` (the self-shadow
    mask) when the job asked for ``output.attached_shadow_mask``; ``penumbra.png`` (255 × the share of
    the solar disc hidden) with ``output.penumbra``; ``objects.png`` and ``shadows.png`` (16-bit instance
    ids) with ``output.instances``; ``footage.jpg`` (the footage frame) and ``footage-overlay.png`` for a
    job timed by footage."""
    owned_summary(queue, job_id, owner)
    served = truth.served_file(name)
    if served is None or index < 0:
        raise JobNotFound(f"no file {name!r}")
    path = served.path(data.job_store(job_id), index)
    if not path.is_file():
        raise JobNotFound("frame file not rendered")
    return FileResponse(path, media_type="image/jpeg" if path.suffix == ".jpg" else "image/png")


@router.get(
    "/{job_id}/archive.zip",
    response_class=StreamingResponse,
    responses={**NOT_FOUND, **UNAVAILABLE,
               200: {"content": {"application/zip": {}},
                     "description": "the sequence. layout=default: masks/, images/, shadowless/ (and attached/, "
                                    "penumbra/, objects/, shadows/, instances.csv, annotations.json when asked for). layout=soba: SOBA/ (images "
                                    "with shadows), annotations/SOBA_train.json (or SOBA_test.json with split=test: "
                                    "COCO-style Object and Shadow pairs), frames.csv, request.json. layout=istd: train_A/ (images with shadows), "
                                    "train_B/ (masks), train_C/ (shadow-free images), frames.csv, request.json; "
                                    "split=test names them test_A/, test_B/, test_C/"},
               422: {"description": "layout=istd or soba for a job without images (output.images false), "
                                    "layout=soba without output.instances, or an unknown layout or split"}},
)
def archive(job_id: str, queue: QueueDep, data: DataDirDep, owner: CallerDep,
            layout: Literal["default", "istd", "soba"] = Query(
                "default", description="default: the contract's folders; istd: the ISTD data set's folders; "
                                       "soba: the SOBA data set's (images and COCO-style instance annotations)"),
            split: Literal["train", "test"] = Query(
                "train", description="layout=istd: the folders' prefix (train_A… or test_A…)")):
    """The whole sequence as a zip, streamed while it is written."""
    state = owned_job(queue, job_id, owner)
    output = truth.output_of(state.request.get("output"))
    if layout in ("istd", "soba") and not truth.Images.active(output):
        from fastapi import HTTPException

        raise HTTPException(status_code=422, detail=[{
            "type": "value_error", "loc": ["query", "layout"],
            "msg": f"the {layout.upper()} layout needs the rendered images; this job was submitted with "
                   "output.images false"}])
    if layout == "soba" and not truth.Instances.active(output):
        from fastapi import HTTPException

        raise HTTPException(status_code=422, detail=[{
            "type": "value_error", "loc": ["query", "layout"],
            "msg": "the SOBA layout needs the instance annotations; this job was submitted without output.instances"}])
    store = data.job_store(job_id)
    if layout == "istd":
        folders = [(f"{split}_{letter}", source) for letter, source in ISTD_FOLDERS.items()]
    elif layout == "soba":
        folders = [("SOBA", FileKind.image.value)]
    else:
        # Each kind's folders (a kind the job did not ask for has no files).
        folders = [(f.folder, f.folder) for f in truth.frame_files(output)]
    job_files = [name for kind in truth.active_kinds(output) for name in kind.job_files] if layout == "default" else []

    def done_frames() -> Iterator[int]:
        for a in range(0, state.frames_total, cfg.FRAMES_BLOCK):
            fr = queue.frame_arrays(job_id, a, min(a + cfg.FRAMES_BLOCK, state.frames_total))
            for k in (fr.status == 1).nonzero()[0].tolist():
                yield a + k
    with_footage = layout == "default" and (store.root / FOOTAGE_DIR).is_dir()

    def members():
        if state.status.value == "finished" and store.frames_csv_path.is_file():
            yield "frames.csv", store.frames_csv_path  # written by the job's last chunk: streamed from disk
        else:
            buf = io.StringIO()
            w = csv.DictWriter(buf, fieldnames=FRAME_TABLE_COLUMNS, extrasaction="ignore", lineterminator="\n")
            w.writeheader()
            for r in frame_rows(state, queue, data):
                w.writerow(r)
            yield "frames.csv", buf.getvalue().encode()
        yield "request.json", json.dumps(state.request, indent=2).encode()
        for i in done_frames():
            name = FRAME_FILE_FORMAT.format(i)
            for folder, source in folders:
                yield f"{folder}/{name}", store.root / source / name
            footage = find_footage(store.root, i) if with_footage else None
            if footage is not None:
                yield f"footage/{footage.name}", footage
                yield f"overlays/{name}", overlay_path(store.root, i)
        if layout == "soba" and (store.root / ANNOTATIONS_JSON).is_file():
            yield f"annotations/SOBA_{split}.json", store.root / ANNOTATIONS_JSON
        for job_file in job_files:
            if (store.root / job_file).is_file():
                yield job_file, store.root / job_file

    return StreamingResponse(
        iter_zip(members()),
        media_type="application/zip",
        headers={"Content-Disposition": f'attachment; filename="shadowgt-{job_id}{"" if layout == "default" else "-" + layout}.zip"'},
    )
