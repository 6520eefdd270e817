"""``/v1/calibrations``: a camera's intrinsics and distortion from chessboard images, as a queued task.

``POST`` (multipart: ``files``, one field a file; ``pattern_cols`` and
``pattern_rows``, inner corners; ``square_size_m``) checks what is cheap (the
form fields, the number of files, each file's image header: format, size, all
one size; no pixel is decoded here), stores the files under
``SHADOWGT_DATA_DIR/calibrations/<id>/`` (their bytes counted to the key's
quota; 507 over it or on a nearly full disk) and answers ``202`` with a status URL.
A worker decodes them and runs Zhang's method through OpenCV
(``shadowgt/calibrate.py``, ``worker/calibrations.py``). ``GET
/v1/calibrations/{id}`` answers the status and, once finished, the ``result``
(the calibrated camera: a job's ``camera.intrinsics``, ``camera.distortion``,
``width_px`` and ``height_px`` as they are). A key may have
``max_active_calibrations_per_key`` calibrations queued or running (429 beyond).
"""

from __future__ import annotations

import json
import shutil

from fastapi import APIRouter, File, Form, HTTPException, Response, UploadFile, status
from starlette.concurrency import run_in_threadpool

from service.auth import CallerDep
from service.deps import DataDirDep, QueueDep, SettingsDep
from service.responses import STORAGE
from service.schemas import BAD_BODY, CalibrationStatus, TaskAccepted
from shadowgt.archive import archive_size
from shadowgt.quota import check_room, writing
from shadowgt.calibrate import (
    MAX_CALIBRATION_IMAGE_PIXELS,
    MAX_CALIBRATION_IMAGES,
    MAX_PATTERN_SIDE,
    MAX_SQUARE_SIZE_M,
    MIN_PATTERN_SIDE,
    MIN_SQUARE_SIZE_M,
    MIN_VIEWS,
    CalibrationInputError,
    check_same_size,
    image_size,
)
from shadowgt.task import INPUT_DIR, PARAMS_FILE, TaskKind, TaskStore

router = APIRouter(prefix="/v1/calibrations", tags=["calibrations"])
KIND = TaskKind.calibration

NOT_FOUND = {404: {"description": "no calibration with that id (or it expired, or is another key's)"},
             401: {"description": "an API key is required (when the service has keys)"}}
RESPONSES = {
    **BAD_BODY,
    401: {"description": "an API key is required (when the service has keys)"},
    413: {"description": "the upload is over max_body_bytes (SHADOWGT_MAX_BODY_BYTES)"},
    422: {"description": "a form field is missing or out of range, a file is not an image or too large, images "
                         f"differ in size, or more than {MAX_CALIBRATION_IMAGES} images; the error names the field "
                         "(files, pattern_cols, pattern_rows, square_size_m)"},
    429: {"description": "this key has max_active_calibrations_per_key calibrations queued or running"},
    503: {"description": "Redis or the data directory is unavailable"},
    **STORAGE,
}


def _invalid(e: CalibrationInputError) -> HTTPException:
    """FastAPI's 422 shape, located at the form field (and the file's position in ``files``)."""
    loc = ["body", e.field] + ([] if e.index is None else [e.index])
    return HTTPException(status_code=422, detail=[{"type": "value_error", "loc": loc, "msg": e.msg}])


def _safe_suffix(name: str) -> str:
    tail = name.rsplit(".", 1)[-1].lower() if "." in name else ""
    return "." + tail if tail.isascii() and tail.isalnum() and len(tail) <= 5 else ""


@router.post("", status_code=status.HTTP_202_ACCEPTED, response_model=TaskAccepted, responses=RESPONSES)
async def create_calibration(
    response: Response,
    owner: CallerDep,
    queue: QueueDep,
    data: DataDirDep,
    settings: SettingsDep,
    files: list[UploadFile] = File(description=f"chessboard images (PNG, JPEG, TIFF, BMP, PPM, WebP), all one size; "
                                                f"{MIN_VIEWS} to {MAX_CALIBRATION_IMAGES}, each at most "
                                                f"{MAX_CALIBRATION_IMAGE_PIXELS} pixels"),
    pattern_cols: int = Form(ge=MIN_PATTERN_SIDE, le=MAX_PATTERN_SIDE, description="inner corners along a row (squares − 1)"),
    pattern_rows: int = Form(ge=MIN_PATTERN_SIDE, le=MAX_PATTERN_SIDE, description="inner corners along a column (squares − 1)"),
    square_size_m: float = Form(ge=MIN_SQUARE_SIZE_M, le=MAX_SQUARE_SIZE_M, allow_inf_nan=False,
                                description="side of one square, metres"),
) -> TaskAccepted:
    """Queue a camera calibration from chessboard views (Zhang's method, OpenCV's ``calibrateCamera``).

    Answers ``202`` with the status URL; the result there holds the intrinsics
    (the contract's pixel convention: ``cx_px`` is OpenCV's cx + 0.5) and
    OpenCV's five distortion coefficients, usable as a job's camera, with the
    RMS reprojection error and each view's. A chessboard found in too few
    images is reported there (``status: "failed"``, ``errors`` naming ``files``).
    """
    if len(files) > MAX_CALIBRATION_IMAGES:
        raise _invalid(CalibrationInputError("files", f"{len(files)} images; at most {MAX_CALIBRATION_IMAGES} a calibration"))
    names = [(f.filename or f"image {k}")[:200] for k, f in enumerate(files)]
    tasks = TaskStore(queue.redis, data.root)

    def headers() -> None:
        sizes = []
        for k, (name, f) in enumerate(zip(names, files)):
            f.file.seek(0)
            sizes.append((name, image_size(f.file, name, k)))
        check_same_size(sizes)

    try:
        await run_in_threadpool(headers)
    except CalibrationInputError as e:
        raise _invalid(e) from None
    incoming = sum(archive_size(f.file) for f in files)
    await run_in_threadpool(check_room, queue.redis, owner, data.root, quota_bytes=settings.quota_bytes_per_key,
                            min_free_disk_bytes=settings.min_free_disk_bytes, incoming_bytes=incoming,
                            what="this calibration's images")
    cal_id = tasks.reserve(KIND, owner, settings.max_active_calibrations_per_key, "max_active_calibrations_per_key")

    def store() -> None:
        folder = tasks.folder(KIND, cal_id)
        with writing("the calibration's images"):
            (folder / INPUT_DIR).mkdir(parents=True, exist_ok=True)
            stored = []
            for k, f in enumerate(files):
                fname = f"{k:03d}{_safe_suffix(names[k])}"
                f.file.seek(0)
                with open(folder / INPUT_DIR / fname, "wb") as out:
                    shutil.copyfileobj(f.file, out)
                stored.append([names[k], fname])
            (folder / PARAMS_FILE).write_text(json.dumps({
                "files": stored, "pattern_cols": pattern_cols, "pattern_rows": pattern_rows,
                "square_size_m": square_size_m}), encoding="utf-8")
            tasks.charge(KIND, cal_id, owner)

    try:
        await run_in_threadpool(store)
        tasks.enqueue(KIND, cal_id)
    except BaseException:
        tasks.discard(KIND, cal_id, owner)
        raise
    url = f"/v1/calibrations/{cal_id}"
    response.headers["Location"] = url
    return TaskAccepted(id=cal_id, status_url=url)


@router.get("/{calibration_id}", response_model=CalibrationStatus, responses={**NOT_FOUND, 503: {"description": "Redis is unreachable"}})
def get_calibration(calibration_id: str, queue: QueueDep, data: DataDirDep, owner: CallerDep) -> dict:
    """A calibration's status (queued, running, finished, failed) and, once finished, its result."""
    return TaskStore(queue.redis, data.root).get(KIND, calibration_id, owner)
