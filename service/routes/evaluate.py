"""``POST /v1/jobs/{id}/evaluate``: score a detector's masks against a job's ground truth.

The body is multipart with one file, ``predictions``: a zip of predicted masks
named like the job's (``masks/000000.png`` or ``000000.png``), one for every
rendered frame. Scoring follows ``shadowgt/evaluation.py`` (threshold 127.5,
counts summed over the set, F-β with β² = 0.3, BER in percent) and the report
carries a per-frame precision and recall plot as base64 PNG. It runs in the
request: masks are read one at a time, memory stays flat.
"""

from __future__ import annotations

import base64
import re
import zipfile

from fastapi import APIRouter, File, UploadFile

from service.auth import CallerDep, owned_job
from service.deps import DataDirDep, QueueDep
from shadowgt.models import RequestFieldError
from shadowgt.queue import JobStatus
from service.responses import field_error_response
from service.schemas import BAD_BODY, EvaluationReport
from shadowgt.store import FRAME_FILE_FORMAT, FileKind
from shadowgt.evaluation import EvaluationError, FramePair, decode_mask, evaluate, precision_recall_plot_png
from shadowgt.pipeline import FrameStatus

router = APIRouter(prefix="/v1/jobs", tags=["evaluation"])

MAX_MEMBER_BYTES = 64 * 1024 * 1024
"""Largest uncompressed zip member (a mask PNG is far smaller)."""
_NAME = re.compile(r"(?:masks/)?([0-9]{6})\.png")
r"""ASCII digits: ``\d`` would take Arabic-Indic (and other Unicode) digits, which int() reads."""
_IGNORED = re.compile(r"(?:^|/)(?:__MACOSX/|\.[^/]*$)")
"""Directory entries, macOS resource forks and hidden files (``.DS_Store``) are skipped."""

RESPONSES = {
    **BAD_BODY,
    404: {"description": "no job with that id"},
    401: {"description": "an API key is required (when the service has keys)"},
    409: {"description": "the job is still queued or running, or has no rendered frame"},
    413: {"description": "the upload is over max_body_bytes (SHADOWGT_MAX_BODY_BYTES)"},
    422: {"description": "the zip cannot be read, a name does not match masks/000000.png or 000000.png, a rendered "
                         "frame has no prediction, a prediction has no rendered frame, or a mask's size differs "
                         "from the frame's; the error names the frame"},
    503: {"description": "Redis is unreachable"},
}


def _invalid(msg: str, *loc):
    return field_error_response(RequestFieldError(("predictions", *loc), msg))


def _conflict(msg: str):
    from fastapi import HTTPException

    return HTTPException(status_code=409, detail=msg)


def predicted_members(zf: zipfile.ZipFile) -> dict[int, zipfile.ZipInfo]:
    """Frame index → zip member, from names ``masks/000000.png`` or ``000000.png``."""
    out: dict[int, zipfile.ZipInfo] = {}
    for info in zf.infolist():
        name = info.filename
        if info.is_dir() or _IGNORED.search(name):
            continue
        m = _NAME.fullmatch(name)
        if m is None:
            raise _invalid(f"{name[:200]!r} is not a mask name: use masks/000000.png or 000000.png (six-digit frame index)",
                           name[:200])
        i = int(m.group(1))
        if i in out:
            raise _invalid(f"frame {i} is in the zip twice ({out[i].filename} and {name})", name)
        if info.file_size > MAX_MEMBER_BYTES:
            raise _invalid(f"{name} is {info.file_size} bytes uncompressed; at most {MAX_MEMBER_BYTES}", name)
        out[i] = info
    return out


@router.post("/{job_id}/evaluate", response_model=EvaluationReport, responses=RESPONSES)
def evaluate_job(job_id: str, queue: QueueDep, data: DataDirDep, owner: CallerDep,
                 predictions: UploadFile = File(description="zip of predicted masks named like the job's masks/")):
    """Precision, recall, F-β (β² = 0.3), IoU and BER of predicted masks against the job's cast-shadow masks.

    Every rendered (done) frame needs a prediction and every prediction a
    rendered frame; sizes must match the frame's. Overall numbers are computed
    from the counts summed over all frames; per-frame numbers come with them
    and a precision/recall plot (``plot_png_base64``).
    """
    state = owned_job(queue, job_id, owner)
    if state.status in (JobStatus.queued, JobStatus.running):
        raise _conflict(f"the job is {state.status.value}: evaluate it once it has ended")
    done = sorted(i for i, r in queue.frame_results(job_id).items() if r[0] == FrameStatus.done.value)
    if not done:
        raise _conflict("the job has no rendered frame to evaluate against")
    try:
        zf = zipfile.ZipFile(predictions.file)
    except (zipfile.BadZipFile, OSError, ValueError):
        raise _invalid("is not a zip file") from None
    store = data.job_store(job_id)
    with zf:
        members = predicted_members(zf)
        missing = [i for i in done if i not in members]
        if missing:
            more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
            raise _invalid(f"no predicted mask for frame {missing[0]} ({FRAME_FILE_FORMAT.format(missing[0])}); "
                           f"{len(missing)} rendered frame(s) lack one: {', '.join(map(str, missing[:5]))}{more}",
                           FRAME_FILE_FORMAT.format(missing[0]))
        done_set = set(done)
        extra = sorted(i for i in members if i not in done_set)
        if extra:
            raise _invalid(f"frame {extra[0]} ({members[extra[0]].filename}) has no rendered ground truth in this job "
                           f"({len(done)} frames are done)", members[extra[0]].filename)

        def read_member(info: zipfile.ZipInfo, size):
            try:
                with zf.open(info) as f:
                    blob = f.read(MAX_MEMBER_BYTES + 1)
            except (zipfile.BadZipFile, OSError, RuntimeError, ValueError) as e:
                raise EvaluationError(info.filename, f"cannot be read from the zip ({type(e).__name__})") from None
            return decode_mask(blob, info.filename, size)

        pairs = [FramePair(
            name=FRAME_FILE_FORMAT.format(i), index=i,
            truth=lambda i=i: decode_mask(store.frame_path(FileKind.mask, i), f"ground truth of frame {i}"),
            predicted=lambda size, info=members[i]: read_member(info, size),
        ) for i in done]
        try:
            report = evaluate(pairs)
        except EvaluationError as e:
            raise _invalid(e.msg if e.name in e.msg else f"{e.name}: {e.msg}", e.name) from None
    report["job_id"] = job_id
    report["plot_png_base64"] = base64.b64encode(
        precision_recall_plot_png(report["frames"], title=f"Per-frame precision and recall, job {job_id[:8]}")).decode()
    return report
