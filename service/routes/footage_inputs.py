"""``/v1/footage``: footage as an input, a video or a zip of stills timed by its own clock.

``POST /v1/footage`` streams the upload (multipart, part ``file``) into the data directory, never
into memory (the body guard bounds it by ``max_footage_bytes``), probes its headers, packets and
EXIF in a bounded process (:func:`shadowgt.footage.probe.probe_bounded`: CPU, memory and wall-clock
limits, at most :data:`PROBES_PER_KEY` at once a key and ``FOOTAGE_PROBES_AT_ONCE`` in all) and
answers 201 with what it holds and when each frame was taken. ``GET`` gives that document, its
frame table, and any frame as a PNG (decoded in a bounded process, then kept beside the footage).
A job takes it as ``time: {"footage": id}``. Footage belongs to the key that uploaded it (another
key's id is a 404), counts to its quota (507 when full) and expires like jobs: ``retention_days``
after it was uploaded or last used by a job, unless a queued or running job uses it.
"""

from __future__ import annotations

import json
import os
import shutil
import threading
import uuid
from collections import Counter
from typing import Iterator

from fastapi import APIRouter, HTTPException, Query, Request, Response, status
from fastapi.responses import FileResponse, JSONResponse, StreamingResponse
from starlette.concurrency import run_in_threadpool
from starlette.requests import ClientDisconnect

from service.auth import CallerDep
from service.deps import DataDirDep, QueueDep, SettingsDep
from service.params import RULES, _error
from service.responses import STORAGE
from service.schemas import BAD_BODY, FootagePublic, FootageTime
from service.streaming_form import StreamedForm, invalid
from shadowgt import settings as cfg
from shadowgt.errors import BoundedProcessError, FootageError, JobNotFound
from shadowgt.footage.info import iso_ns
from shadowgt.footage.probe import probe_bounded
from shadowgt.footage.store import SOURCE_FILE, FootageStore, frame_png_bounded
from shadowgt.queue import JobStatus
from shadowgt.quota import check_room

router = APIRouter(prefix="/v1/footage", tags=["footage"])

PROBES_PER_KEY = 2
"""Probes and frame decodes of one key at once; more answer 429."""
FORM_FIELDS = {"start", "speedup", "interval_s", "timezone"}
NUMBER_FIELDS = ("speedup", "interval_s")
_in_flight: Counter[str] = Counter()
_lock = threading.Lock()
_slots = threading.BoundedSemaphore(cfg.FOOTAGE_PROBES_AT_ONCE)

NOT_FOUND = {404: {"description": "no footage with that id (or it is another key's)"},
             401: {"description": "an API key is required (when the service has keys)"}}
BUSY = {429: {"description": f"this key already has {PROBES_PER_KEY} footage probes or decodes running"},
        503: {"description": f"the API runs {cfg.FOOTAGE_PROBES_AT_ONCE} footage probes or decodes (all keys); retry"}}
UPLOAD = {**BAD_BODY, **STORAGE, **NOT_FOUND, **BUSY,
          201: {"description": "stored and probed; follow Location",
                "headers": {"Location": {"description": "the footage's URL", "schema": {"type": "string"}}}},
          408: {"description": "the upload arrived too slowly (body_timeout_s, then 256 KiB/s on average)"},
          413: {"description": "the file is over max_footage_bytes (SHADOWGT_MAX_FOOTAGE_BYTES), or its probe reached "
                               "its CPU, memory or time limit"},
          422: {"description": "each error names its field: file (corrupt, truncated, an unknown container, no "
                               "timestamps, mixed still sizes, a rotation that is no quarter turn, over the camera "
                               "limit, a zip bomb, an ambiguous local time), start (missing for a video without a "
                               "creation time: give start), speedup, interval_s, timezone"}}
UPLOAD_BODY = {"requestBody": {"required": True, "content": {"multipart/form-data": {"schema": {
    "type": "object", "required": ["file"], "additionalProperties": False,
    "properties": {
        "file": {"type": "string", "format": "binary",
                 "description": "a video (MP4, MOV, MKV, AVI, WebM) or a zip of stills (JPEG, PNG, TIFF)"},
        "start": {"type": "string", "description": "the first frame's instant, ISO 8601 with an offset (without one: "
                                                   "local in timezone); overrides the container's or the EXIF clock"},
        "speedup": {"type": "number", "description": "videos: real seconds a second of video spans (a time-lapse "
                                                     "video); default 1"},
        "interval_s": {"type": "number", "description": "stills without timestamps: one still every interval_s "
                                                        "seconds from start, in file-name order"},
        "timezone": {"type": "string", "description": "IANA zone of EXIF (or AVI) times without a UTC offset"}}}}}}}


def footage_store(queue, data) -> FootageStore:
    return FootageStore(queue.redis, data.root)


def probe_options(fields: dict[str, str]) -> dict:
    """The probe's keyword arguments from the form's text fields (numbers as JSON writes them: 422 else)."""
    errors = [_error("body", name, RULES[float], fields[name]) for name in NUMBER_FIELDS
              if name in fields and not RULES[float].check(fields[name])]
    if errors:
        from fastapi.exceptions import RequestValidationError

        raise RequestValidationError(errors)
    options: dict = {name: fields[name] for name in ("start", "timezone") if name in fields}
    options.update({name: float(fields[name]) for name in NUMBER_FIELDS if name in fields})
    return options


def _slot(owner: str):
    """A probe or decode slot for ``owner`` (429 or 503 when none is free); returns its release."""
    with _lock:
        if _in_flight[owner] >= PROBES_PER_KEY:
            raise HTTPException(status_code=429, detail=f"{PROBES_PER_KEY} footage probes or decodes of this key are "
                                                        "running; retry when one has answered", headers={"Retry-After": "2"})
        if not _slots.acquire(blocking=False):
            raise HTTPException(status_code=503, detail=f"the API runs {cfg.FOOTAGE_PROBES_AT_ONCE} footage probes or "
                                                        "decodes; retry shortly", headers={"Retry-After": "2"})
        _in_flight[owner] += 1

    def release() -> None:
        with _lock:
            _slots.release()
            _in_flight[owner] -= 1
            if _in_flight[owner] <= 0:
                del _in_flight[owner]

    return release


@router.post("", status_code=status.HTTP_201_CREATED, response_model=FootagePublic, responses=UPLOAD,
             openapi_extra=UPLOAD_BODY)
async def create_footage(request: Request, response: Response, owner: CallerDep, data: DataDirDep,
                         settings: SettingsDep, queue: QueueDep):
    """Store a video or a zip of stills, probe when each frame was taken, and answer what it holds.

    Times come from the container (``creation_time`` + each frame's pts × ``speedup``), from EXIF
    (``DateTimeOriginal`` + ``SubSecTimeOriginal`` + ``OffsetTimeOriginal``) or from ``start``
    (+ ``interval_s`` for stills): the rules are in the guide's *Footage as an input*.
    """
    store = footage_store(queue, data)
    declared = request.headers.get("content-length", "")
    room = {"quota_bytes": settings.quota_bytes_per_key, "min_free_disk_bytes": settings.min_free_disk_bytes,
            "what": "this footage"}
    await run_in_threadpool(check_room, queue.redis, owner, data.root,
                            incoming_bytes=int(declared) if declared.isdigit() else 0, **room)
    footage_id, staging = await run_in_threadpool(store.new_staging)
    try:
        form = StreamedForm("file", staging / SOURCE_FILE, FORM_FIELDS, settings.max_footage_bytes)
        try:
            options = probe_options(await form.read(request))
        except ClientDisconnect:
            return Response(status_code=400)  # the client went (or the body guard answered for it)
        release = _slot(owner)
        try:
            info = await run_in_threadpool(probe_bounded, staging / SOURCE_FILE, cpu_s=settings.footage_probe_cpu_s,
                                           memory_bytes=settings.footage_probe_memory_bytes,
                                           timeout_s=settings.footage_probe_timeout_s, **options)
        except FootageError as e:
            raise invalid(e.field, e.msg) from None
        except BoundedProcessError as e:
            raise invalid("file", f"{e}: the footage costs more to probe than an upload may (cut it into parts)",
                          413) from None
        finally:
            release()
        await run_in_threadpool(check_room, queue.redis, owner, data.root, incoming_bytes=form.file_bytes,
                                **{**room, "min_free_disk_bytes": 0})
        doc = await run_in_threadpool(store.commit, footage_id, staging, info, owner, {"filename": form.filename})
    finally:
        shutil.rmtree(staging, ignore_errors=True)  # gone already once committed (renamed into place)
    if settings.retention_days:
        queue.schedule_sweep(settings.sweep_interval_s)
    response.headers["Location"] = f"/v1/footage/{footage_id}"
    return doc


@router.get("/{footage_id}", response_model=FootagePublic, responses=NOT_FOUND)
def get_footage(footage_id: str, owner: CallerDep, data: DataDirDep, queue: QueueDep):
    """What the footage holds: kind, frames, size, first and last instants, time source, rate, warnings."""
    return footage_store(queue, data).document(footage_id, owner)


TIMES_HEADERS = {"X-Total-Count": {"description": "frames in the footage", "schema": {"type": "integer"}}}


@router.get("/{footage_id}/times", response_model=list[FootageTime],
            responses={**NOT_FOUND, 200: {"headers": TIMES_HEADERS}})
def footage_times(footage_id: str, owner: CallerDep, data: DataDirDep, queue: QueueDep,
                  offset: int = Query(0, ge=0, description="the first frame"),
                  limit: int | None = Query(None, ge=1, le=cfg.MAX_FRAMES_PAGE,
                                            description=f"frames in the page (at most {cfg.MAX_FRAMES_PAGE}); without "
                                                        "it the whole table from offset is streamed")):
    """The footage's frame table: each frame's number, video time (``pts_s``) and instant (UTC, to the nanosecond)."""
    info = footage_store(queue, data).info(footage_id, owner)
    total = info.frames
    stop = total if limit is None else min(total, offset + limit)

    def rows(a: int, b: int) -> list[dict]:
        pts = info.pts_s[a:b].tolist()
        return [{"frame": a + k, "pts_s": p, "time_utc": iso_ns(t)}
                for k, (p, t) in enumerate(zip(pts, info.time_utc_ns[a:b].tolist()))]

    headers = {"X-Total-Count": str(total)}
    if limit is not None:
        return JSONResponse(rows(offset, stop), headers=headers)

    def body() -> Iterator[bytes]:
        yield b"["
        for a in range(offset, stop, cfg.FRAMES_BLOCK):
            block = json.dumps(rows(a, min(stop, a + cfg.FRAMES_BLOCK)), separators=(",", ":")).encode()[1:-1]
            yield (b"," if a > offset else b"") + block
        yield b"]"

    return StreamingResponse(body(), media_type="application/json", headers=headers)


@router.get("/{footage_id}/frames/{index}.png", response_class=FileResponse,
            responses={**NOT_FOUND, **BUSY, 404: {"description": "no footage with that id, or no such frame"},
                       200: {"content": {"image/png": {}}, "description": "the decoded frame, RGB, upright"},
                       422: {"description": "the frame cannot be decoded (the file is corrupt past its headers), "
                                            "or its decode reached its time or memory limit: names index"}})
def footage_frame(footage_id: str, index: int, owner: CallerDep, data: DataDirDep, queue: QueueDep,
                  settings: SettingsDep):
    """Frame ``index`` as PNG: a backdrop for previews and for clicking pose points.

    Decoded in a bounded process (never in the API), the first time it is asked for; then kept
    beside the footage (its bytes count to the key's quota while there is room)."""
    store = footage_store(queue, data)
    frames = int(store.document(footage_id, owner)["frames"])
    if not 0 <= index < frames:
        raise JobNotFound(f"frame {index}: the footage has frames 0 to {frames - 1}")
    path = store.frame_path(footage_id, index)
    if path.is_file():
        return FileResponse(path, media_type="image/png")
    path.parent.mkdir(exist_ok=True)
    tmp = path.with_name(f".{path.stem}-{uuid.uuid4().hex}.png")
    release = _slot(owner)
    try:
        nbytes = frame_png_bounded(store.folder(footage_id), index, tmp, timeout_s=cfg.FOOTAGE_FRAME_TIMEOUT_S,
                                   memory_bytes=settings.footage_probe_memory_bytes)
    except (FootageError, BoundedProcessError) as e:
        tmp.unlink(missing_ok=True)
        raise HTTPException(status_code=422, detail=[{"type": "value_error", "loc": ["path", "index"],
                                                      "msg": f"frame {index}: {getattr(e, 'msg', e)}"}]) from None
    finally:
        release()
    try:
        check_room(queue.redis, owner, data.root, quota_bytes=settings.quota_bytes_per_key,
                   min_free_disk_bytes=settings.min_free_disk_bytes, incoming_bytes=nbytes, what="a decoded frame")
    except Exception:  # no room to keep it (the quota, the disk): served once, not kept
        blob = tmp.read_bytes()
        tmp.unlink(missing_ok=True)
        return Response(blob, media_type="image/png")
    os.replace(tmp, path)
    store.charge_file(footage_id, owner, nbytes)
    return FileResponse(path, media_type="image/png")


@router.delete("/{footage_id}", status_code=status.HTTP_204_NO_CONTENT, response_class=Response,
               responses={**NOT_FOUND, 409: {"description": "a queued or running job uses it"}})
def delete_footage(footage_id: str, owner: CallerDep, data: DataDirDep, queue: QueueDep):
    """Remove the footage and its decoded frames; its bytes go back to the key's quota. Jobs that used it
    keep their files (their overlays are made)."""
    store = footage_store(queue, data)
    store.check_owner(footage_id, owner)
    busy = [j for j in store.users(footage_id) if queue.status(j) in (JobStatus.queued, JobStatus.running)]
    if busy:
        raise HTTPException(status_code=409, detail=f"job {busy[0]} uses this footage and has not ended: cancel it "
                                                    "(DELETE /v1/jobs/{id}) or wait for it first")
    store.remove(footage_id)
    return Response(status_code=204)

