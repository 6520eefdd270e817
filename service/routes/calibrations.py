"""``POST /v1/calibrations``: a camera's intrinsics and distortion from chessboard images.

Multipart form: ``files`` (the images, one field a file), ``pattern_cols`` and
``pattern_rows`` (inner corners), ``square_size_m``. Zhang's method through
OpenCV (``shadowgt/calibrate.py``). It runs synchronously in the request, so the
number and size of images are capped (``MAX_CALIBRATION_IMAGES``,
``MAX_CALIBRATION_IMAGE_PIXELS``, and the body limit ``max_body_bytes``);
nothing is stored. The response's ``camera`` is a job's ``camera.intrinsics``,
``camera.distortion``, ``width_px`` and ``height_px`` as they are.
"""

from __future__ import annotations

from fastapi import APIRouter, File, Form, HTTPException, UploadFile
from starlette.concurrency import run_in_threadpool

from service.auth import CallerDep
from service.schemas import BAD_BODY, CalibrationPublic
from shadowgt.calibrate import (
    MAX_CALIBRATION_IMAGE_PIXELS,
    MAX_CALIBRATION_IMAGES,
    MAX_PATTERN_SIDE,
    MAX_SQUARE_SIZE_M,
    MIN_PATTERN_SIDE,
    MIN_SQUARE_SIZE_M,
    MIN_VIEWS,
    CalibrationInputError,
    calibrate_chessboard,
    decode_gray,
)

router = APIRouter(prefix="/v1/calibrations", tags=["calibrations"])

RESPONSES = {
    **BAD_BODY,
    401: {"description": "an API key is required (when the service has keys)"},
    413: {"description": "the upload is over max_body_bytes (SHADOWGT_MAX_BODY_BYTES)"},
    422: {"description": "a form field is missing or out of range, a file is not an image or too large, images "
                         f"differ in size, more than {MAX_CALIBRATION_IMAGES} images, no chessboard found in any "
                         f"image, or found in fewer than {MIN_VIEWS}; the error names the field (files, "
                         "pattern_cols, pattern_rows, square_size_m)"},
}


def _invalid(e: CalibrationInputError) -> HTTPException:
    """FastAPI's 422 shape, located at the form field (and the file's position in ``files``)."""
    loc = ["body", e.field] + ([] if e.index is None else [e.index])
    return HTTPException(status_code=422, detail=[{"type": "value_error", "loc": loc, "msg": e.msg}])


@router.post("", response_model=CalibrationPublic, responses=RESPONSES)
async def create_calibration(
    owner: CallerDep,
    files: list[UploadFile] = File(description=f"chessboard images (PNG, JPEG, TIFF, BMP, PPM, WebP), all one size; "
                                                f"{MIN_VIEWS} to {MAX_CALIBRATION_IMAGES}, each at most "
                                                f"{MAX_CALIBRATION_IMAGE_PIXELS} pixels"),
    pattern_cols: int = Form(ge=MIN_PATTERN_SIDE, le=MAX_PATTERN_SIDE, description="inner corners along a row (squares − 1)"),
    pattern_rows: int = Form(ge=MIN_PATTERN_SIDE, le=MAX_PATTERN_SIDE, description="inner corners along a column (squares − 1)"),
    square_size_m: float = Form(ge=MIN_SQUARE_SIZE_M, le=MAX_SQUARE_SIZE_M, allow_inf_nan=False,
                                description="side of one square, metres"),
) -> dict:
    """Calibrate a camera from chessboard views (Zhang's method, OpenCV's ``calibrateCamera``).

    Returns the intrinsics (the contract's pixel convention: ``cx_px`` is
    OpenCV's cx + 0.5) and OpenCV's five distortion coefficients, usable as a
    job's camera, with the RMS reprojection error and each view's.
    """
    if len(files) > MAX_CALIBRATION_IMAGES:
        raise _invalid(CalibrationInputError("files", f"{len(files)} images; at most {MAX_CALIBRATION_IMAGES} a calibration"))
    blobs = [(((f.filename or f"image {k}")[:200]), await f.read()) for k, f in enumerate(files)]

    def work() -> dict:
        images = [(name, decode_gray(data, name, k)) for k, (name, data) in enumerate(blobs)]
        return calibrate_chessboard(images, pattern_cols, pattern_rows, square_size_m).public()

    try:
        return await run_in_threadpool(work)
    except CalibrationInputError as e:
        raise _invalid(e) from None
