"""``POST /v1/jobs/{id}/evaluate``: score a detector's masks against a job's ground truth, as a queued task.

The body is multipart with one file, ``predictions``: a zip of predicted masks
named like the job's (``masks/000000.png`` or ``000000.png``), one for every
rendered frame; for a footage-timed job they may instead be named by footage
frame (``footage_000123.png``, hand-labelled frames of the footage): any of the
job's rendered frames, each once. The API checks the zip (its directory: names, methods, sizes,
ratios, by the rules of :mod:`shadowgt.archive`; then every member inflated once
against its CRC, off the event loop and bounded by
``MAX_PREDICTIONS_UNCOMPRESSED_BYTES``), so a corrupt or hostile zip
is a 422 naming the member; it decodes no image. A form field ``ignore_penumbra``
(default false) leaves the pixels the sun half-lights (the job's ``penumbra/``,
``output.penumbra``) out of every count, as ``shadowgt.evaluate`` does; for a job
rendered without ``output.penumbra`` it is a 422 naming ``ignore_penumbra``. It stores the zip under
``SHADOWGT_DATA_DIR/evaluations/<eid>/`` (its bytes counted to the key's quota;
507 over it or on a nearly full disk) and answers ``202`` with
``/v1/jobs/{id}/evaluations/{eid}``; a worker scores it
(``worker/evaluations.py``, ``shadowgt/evaluation.py``: threshold 127.5,
counts summed over the set, F-β with β² = 0.3, BER in percent, a per-frame
precision and recall plot as base64 PNG). A key may have
``max_active_evaluations_per_key`` evaluations queued or running (429 beyond).
"""

from __future__ import annotations

import json
import shutil

from fastapi import APIRouter, File, Form, HTTPException, Response, UploadFile, status
from starlette.concurrency import run_in_threadpool

from service.auth import CallerDep, owned_job
from service.deps import DataDirDep, QueueDep, SettingsDep
from service.responses import STORAGE, field_error_response
from service.schemas import BAD_BODY, EvaluationStatus, TaskAccepted
from shadowgt.archive import archive_size
from shadowgt.errors import JobNotFound
from shadowgt.evaluation import EvaluationError, check_predictions, open_predictions, prediction_members
from shadowgt.request import RequestFieldError
from shadowgt.pipeline import FrameStatus
from shadowgt.queue import JobStatus
from shadowgt.quota import check_room, writing
from shadowgt import truth
from shadowgt.task import INPUT_DIR, PARAMS_FILE, TaskKind, TaskStore
from shadowgt.timeline import stored_footage_frames

router = APIRouter(prefix="/v1/jobs", tags=["evaluation"])

KIND = TaskKind.evaluation
PREDICTIONS_FILE = "predictions.zip"

RESPONSES = {
    **BAD_BODY,
    404: {"description": "no job with that id"},
    401: {"description": "an API key is required (when the service has keys)"},
    409: {"description": "the job is still queued or running, or has no rendered frame"},
    413: {"description": "the upload is over max_body_bytes (SHADOWGT_MAX_BODY_BYTES)"},
    422: {"description": "the zip cannot be read (truncated, corrupt deflate or LZMA data, a bad CRC, an unsupported "
                         "compression method, a zip bomb), a name does not match masks/000000.png or 000000.png (or, "
                         "for a footage-timed job, footage_000123.png: one of its footage frames), a "
                         "rendered frame has no prediction, or a prediction has no rendered frame; the error names "
                         "the member; ignore_penumbra for a job rendered without output.penumbra (or not a boolean)"},
    429: {"description": "this key has max_active_evaluations_per_key evaluations queued or running"},
    503: {"description": "Redis or the data directory is unavailable"},
    **STORAGE,
}


def _invalid(e: EvaluationError):
    msg = e.msg if e.name in e.msg else f"{e.name}: {e.msg}"
    loc = ("predictions",) if e.name == "predictions" else ("predictions", e.name)
    return field_error_response(RequestFieldError(loc, msg))


@router.post("/{job_id}/evaluate", status_code=status.HTTP_202_ACCEPTED, response_model=TaskAccepted,
             responses=RESPONSES)
async def evaluate_job(job_id: str, response: Response, queue: QueueDep, data: DataDirDep, owner: CallerDep,
                       settings: SettingsDep,
                       predictions: UploadFile = File(description="zip of predicted masks named like the job's masks/"),
                       ignore_penumbra: bool = Form(
                           False, description="leave pixels with a penumbra value strictly between 0 and 255 (the "
                                              "job's penumbra/, output.penumbra) out of every count; the report says "
                                              "how many (ignored_pixels)")
                       ) -> TaskAccepted:
    """Queue the scoring of predicted masks against the job's cast-shadow masks: precision, recall,
    F-β (β² = 0.3), IoU and BER.

    Every rendered (done) frame needs a prediction and every prediction a
    rendered frame; sizes must match the frame's (checked by the worker: the
    evaluation then fails naming the frame). Overall numbers are computed from
    the counts summed over all frames; per-frame numbers come with them and a
    precision/recall plot (``plot_png_base64``), at the status URL once finished.
    With ``ignore_penumbra`` the penumbra's pixels are left out of every count
    (``ignored_pixels`` overall and per frame).
    """
    state = await run_in_threadpool(owned_job, queue, job_id, owner)
    if state.status in (JobStatus.queued, JobStatus.running):
        raise HTTPException(status_code=409, detail=f"the job is {state.status.value}: evaluate it once it has ended")
    if ignore_penumbra and not truth.Penumbra.active(truth.output_of(state.request.get("output"))):
        # Known from the job's request: no penumbra/ was ever rendered. A file missing later is the worker's 4xx-style error.
        raise field_error_response(RequestFieldError(
            ("ignore_penumbra",), "this job was rendered without output.penumbra, so it has no penumbra/ to leave "
                                  "out; submit it with output.penumbra true, or evaluate without ignore_penumbra"))
    results = await run_in_threadpool(queue.frame_results, job_id)
    done = sorted(i for i, r in results.items() if r[0] == FrameStatus.done.value)
    if not done:
        raise HTTPException(status_code=409, detail="the job has no rendered frame to evaluate against")
    tasks = TaskStore(queue.redis, data.root)

    size = archive_size(predictions.file)
    await run_in_threadpool(check_room, queue.redis, owner, data.root, quota_bytes=settings.quota_bytes_per_key,
                            min_free_disk_bytes=settings.min_free_disk_bytes, incoming_bytes=size,
                            what="this evaluation's zip")

    footage_frames = await run_in_threadpool(stored_footage_frames, data.job_store(job_id))

    def check() -> None:
        f = predictions.file
        f.seek(0)
        with open_predictions(f) as zf:
            members = prediction_members(zf, done, size, footage_frames)
            check_predictions(zf, members)

    # The slot first: a key at its limit cannot make the API inflate zips either.
    eval_id = tasks.reserve(KIND, owner, settings.max_active_evaluations_per_key, "max_active_evaluations_per_key",
                            job_id=job_id)
    try:
        await run_in_threadpool(check)
    except BaseException as e:
        tasks.discard(KIND, eval_id, owner)
        if isinstance(e, EvaluationError):
            raise _invalid(e) from None
        raise

    def store() -> None:
        folder = tasks.folder(KIND, eval_id)
        with writing("the predictions"):
            (folder / INPUT_DIR).mkdir(parents=True, exist_ok=True)
            predictions.file.seek(0)
            with open(folder / INPUT_DIR / PREDICTIONS_FILE, "wb") as out:
                shutil.copyfileobj(predictions.file, out)
            (folder / PARAMS_FILE).write_text(json.dumps({"job_id": job_id, "rendered": done,
                                                          "ignore_penumbra": ignore_penumbra}), encoding="utf-8")
            tasks.charge(KIND, eval_id, owner)

    try:
        await run_in_threadpool(store)
        tasks.enqueue(KIND, eval_id)
    except BaseException:
        tasks.discard(KIND, eval_id, owner)
        raise
    url = f"/v1/jobs/{job_id}/evaluations/{eval_id}"
    response.headers["Location"] = url
    return TaskAccepted(id=eval_id, status_url=url)


@router.get("/{job_id}/evaluations/{evaluation_id}", response_model=EvaluationStatus,
            responses={404: {"description": "no such job or evaluation (or another key's)"},
                       401: {"description": "an API key is required (when the service has keys)"},
                       503: {"description": "Redis is unreachable"}})
def get_evaluation(job_id: str, evaluation_id: str, queue: QueueDep, data: DataDirDep, owner: CallerDep) -> dict:
    """An evaluation's status (queued, running, finished, failed) and, once finished, its report."""
    st = TaskStore(queue.redis, data.root).get(KIND, evaluation_id, owner)
    if st.get("job_id") != job_id:
        raise JobNotFound(evaluation_id)
    return st
