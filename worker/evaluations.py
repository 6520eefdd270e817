"""RQ entry point: score the predicted masks a ``POST /v1/jobs/{id}/evaluate`` stored."""

from __future__ import annotations

import base64
import json
import logging

from shadowgt.evaluation import (
    EvaluationError,
    FramePair,
    check_penumbra_files,
    decode_mask,
    evaluate,
    open_predictions,
    penumbra_ignore,
    precision_recall_plot_png,
    prediction_members,
    read_member,
)
from shadowgt.truth.penumbra import penumbra_path
from shadowgt.settings import get_settings
from shadowgt.store import FRAME_FILE_FORMAT, DataDir, FileKind
from shadowgt.task import INPUT_DIR, PARAMS_FILE, TaskKind
from worker.tasks import task_store

log = logging.getLogger("shadowgt.worker")
KIND = TaskKind.evaluation
PREDICTIONS_FILE = "predictions.zip"


def run_evaluation(evaluation_id: str) -> dict:
    """Score each stored prediction against the job's mask, one frame at a time; store ``result.json``."""
    store = task_store()
    state = store.state(KIND, evaluation_id)
    if not state:
        return {"skipped": "expired"}
    store.start(KIND, evaluation_id)
    folder = store.folder(KIND, evaluation_id)
    try:
        store.prune_old(KIND)
        params = json.loads((folder / PARAMS_FILE).read_text(encoding="utf-8"))
        job_id, rendered = params["job_id"], params["rendered"]
        ignore_penumbra = bool(params.get("ignore_penumbra", False))
        truth = DataDir(get_settings().data_dir).job_store(job_id)
        if ignore_penumbra:
            # The API checked the job asked for output.penumbra; its files could still be gone (a purge).
            check_penumbra_files([penumbra_path(truth, i) for i in sorted(rendered)])
        zip_path = folder / INPUT_DIR / PREDICTIONS_FILE
        with open_predictions(zip_path) as zf:
            members = prediction_members(zf, rendered, zip_path.stat().st_size)
            pairs = [FramePair(
                name=FRAME_FILE_FORMAT.format(i), index=i,
                truth=lambda i=i: decode_mask(truth.frame_path(FileKind.mask, i), f"ground truth of frame {i}"),
                predicted=lambda size, info=members[i]: decode_mask(read_member(zf, info), info.filename, size),
                ignore=(lambda size, i=i: penumbra_ignore(penumbra_path(truth, i), size)) if ignore_penumbra else None,
            ) for i in sorted(members)]
            report = evaluate(pairs)
        report["job_id"] = job_id
        report["plot_png_base64"] = base64.b64encode(precision_recall_plot_png(
            report["frames"], title=f"Per-frame precision and recall, job {job_id[:8]}")).decode()
    except EvaluationError as e:
        msg = e.msg if e.name in e.msg else f"{e.name}: {e.msg}"
        loc = ["body", "predictions", e.name] if e.field == "predictions" else ["body", e.field]
        store.fail(KIND, evaluation_id, msg, [{"type": "value_error", "loc": loc, "msg": msg}])
        return {"failed": msg}
    except Exception as e:
        log.exception("evaluation %s failed", evaluation_id)
        store.fail(KIND, evaluation_id, f"{type(e).__name__}: {e}")
        return {"failed": str(e)}
    store.finish(KIND, evaluation_id, report)
    return {"frames": report["overall"]["frames"]}
