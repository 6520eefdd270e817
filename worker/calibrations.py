"""RQ entry point: calibrate a camera from the chessboard images a ``POST /v1/calibrations`` stored."""

from __future__ import annotations

import json
import logging

from shadowgt.calibrate import CalibrationInputError, calibrate_chessboard, decode_gray
from shadowgt.task import INPUT_DIR, PARAMS_FILE, TaskKind
from worker.tasks import task_store

log = logging.getLogger("shadowgt.worker")
KIND = TaskKind.calibration


def run_calibration(calibration_id: str) -> dict:
    """Decode the stored images, find the chessboards, calibrate (OpenCV), store ``result.json``."""
    store = task_store()
    if not store.state(KIND, calibration_id):
        return {"skipped": "expired"}
    store.start(KIND, calibration_id)
    folder = store.folder(KIND, calibration_id)
    try:
        store.prune_old(KIND)
        params = json.loads((folder / PARAMS_FILE).read_text(encoding="utf-8"))
        images = [(name, decode_gray(folder / INPUT_DIR / stored, name, k))
                  for k, (name, stored) in enumerate(params["files"])]
        result = calibrate_chessboard(images, params["pattern_cols"], params["pattern_rows"],
                                      params["square_size_m"]).public()
    except CalibrationInputError as e:
        loc = ["body", e.field] + ([] if e.index is None else [e.index])
        store.fail(KIND, calibration_id, str(e), [{"type": "value_error", "loc": loc, "msg": e.msg}])
        return {"failed": str(e)}
    except Exception as e:  # whoever waits needs the reason, not a task that never ends
        log.exception("calibration %s failed", calibration_id)
        store.fail(KIND, calibration_id, f"{type(e).__name__}: {e}")
        return {"failed": str(e)}
    store.finish(KIND, calibration_id, result)
    return {"images_used": result["images_used"]}
