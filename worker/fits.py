"""RQ entry point: fit the request a ``POST /v1/fits`` stored to its labelled frames (``shadowgt.fit``).

The fit reads its labels' image assets from the data directory (the key that
posted it owns them), renders every candidate in POV-Ray processes of its own
(sandboxed like a job's), reports its progress in the task's state after each
batch of renders, and stops within about ``CANCEL_POLL_S`` once the fit is
canceled (``DELETE /v1/fits/{id}``): a thread watches the task's status and sets
the POV-Ray runner's cancel event. ``result.json`` and ``plot.png`` go beside
its ``params.json``.
"""

from __future__ import annotations

import json
import logging
import threading

from shadowgt.errors import FitError, RenderCanceled
from shadowgt.settings import get_settings
from shadowgt.store import atomic_write
from shadowgt.task import CANCELED, PARAMS_FILE, TaskKind, task_key
from worker.cancel import CancelWatch
from worker.tasks import task_store

log = logging.getLogger("shadowgt.worker")
KIND = TaskKind.fit
PLOT_FILE = "plot.png"
SCRATCH_DIR = "scratch"


def run_fit(fit_id: str) -> dict:
    """Run the stored fit; store ``result.json`` and ``plot.png``, or fail naming the field at fault."""
    store = task_store()
    state = store.state(KIND, fit_id)
    if not state:
        return {"skipped": "expired"}
    if state.get("status") == CANCELED:
        return {"skipped": "canceled"}
    store.start(KIND, fit_id)
    folder = store.folder(KIND, fit_id)
    try:
        store.prune_old(KIND)
        params = json.loads((folder / PARAMS_FILE).read_text(encoding="utf-8"))
        with CancelWatch(store.redis, fit_id, key=task_key(KIND, fit_id), stopping={CANCELED.encode()}) as watch:
            result = _fit(store, fit_id, params, watch.event, folder)
    except FitError as e:
        msg = f"{'.'.join(map(str, e.loc))}: {e.msg}"
        store.fail(KIND, fit_id, msg, [{"type": "value_error", "loc": ["body", *e.loc], "msg": e.msg}])
        return {"failed": msg}
    except RenderCanceled:
        log.info("fit %s was canceled", fit_id)
        return {"canceled": True}
    except Exception as e:  # whoever waits needs the reason, not a fit that never ends
        log.exception("fit %s failed", fit_id)
        store.fail(KIND, fit_id, f"{type(e).__name__}: {e}")
        return {"failed": str(e)}
    if store.state(KIND, fit_id).get("status") == CANCELED:
        return {"canceled": True}
    atomic_write(folder / PLOT_FILE, result.plot_png())
    store.finish(KIND, fit_id, {**result.as_dict(), "plot_url": f"/v1/fits/{fit_id}/{PLOT_FILE}"})
    return {"renders": result.renders, "elapsed_s": result.elapsed_s}


def _fit(store, fit_id: str, params: dict, cancel: threading.Event, folder):
    import shadowgt
    from shadowgt.assets import AssetNotFound, AssetStore
    from shadowgt.request import JobRequest
    from shadowgt.povray import PovrayRunner

    s = get_settings()
    owner = params.get("owner", "")
    assets = AssetStore.in_data_dir(s.data_dir)

    def source(asset_id: str, loc: tuple):
        try:
            return assets.data_path(asset_id, owner)
        except AssetNotFound:
            raise FitError(loc, "no such asset (it was removed since the fit was posted)") from None

    def progress(p: dict) -> None:
        total = max(1, p["max_renders"])
        store.report(KIND, fit_id, {**p, "fraction": round(min(1.0, p["renders"] / total), 4)})

    request = JobRequest.model_validate(params["request"])
    footage = _footage(store.redis, s.data_dir, request, owner)
    runner = PovrayRunner(povray=s.povray, timeout_s=s.povray_timeout_s, sandbox=s.sandbox, cancel=cancel)
    scratch = folder / SCRATCH_DIR
    scratch.mkdir(parents=True, exist_ok=True)
    try:
        return shadowgt.fit(request, params["labels"], free=params["free"], holdout=params.get("holdout", []),
                            max_renders=params.get("max_renders"), method=params.get("method", "cmaes"),
                            runner=runner, progress=progress, should_stop=cancel.is_set, source=source,
                            scratch_dir=scratch, footage=footage)
    finally:
        import shutil

        shutil.rmtree(scratch, ignore_errors=True)


def _footage(connection, data_dir, request, owner: str):
    """A footage-timed request's footage (its frames' times place ``footage_frame`` labels), or None."""
    from shadowgt.footage.reference import footage_for
    from shadowgt.footage.store import FootageStore
    from shadowgt.request import RequestFieldError

    try:
        ref = footage_for(request, FootageStore(connection, data_dir), owner)
    except RequestFieldError as e:
        raise FitError(("request", *e.loc), f"{e.msg} (it was removed since the fit was posted)") from None
    return ref.info if ref is not None else None
