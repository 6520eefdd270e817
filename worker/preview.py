"""RQ entry points for lab previews (see :mod:`shadowgt.preview` for the state and files)."""

from __future__ import annotations

import json
import logging
import time

import numpy as np
import redis
from PIL import Image

from shadowgt.mask import encode_png
from shadowgt.preview import (
    BACKDROP_OVERLAY_FILE,
    OVERLAY_FILE,
    overlay_png,
    preview_key,
    preview_store,
    prune_old_previews,
    release_preview,
    set_preview_state as _set,
)
from shadowgt.queue import utc_now_iso
from shadowgt.settings import get_settings
from shadowgt.store import FileKind, atomic_write

log = logging.getLogger("shadowgt.preview")


def _connection() -> redis.Redis:
    from rq import get_current_job

    job = get_current_job()
    return job.connection if job is not None else redis.Redis.from_url(get_settings().redis_url)


def render_preview(preview_id: str) -> dict:
    """RQ entry point: render the preview's one frame and its overlay."""
    conn = _connection()
    key = preview_key(preview_id)
    state = {k.decode(): v.decode() for k, v in conn.hgetall(key).items()}
    if not state:
        return {"skipped": "expired"}
    try:
        return _render(conn, preview_id, state)
    finally:
        release_preview(conn, preview_id)


def _render(conn: redis.Redis, preview_id: str, state: dict) -> dict:
    from shadowgt.request import JobRequest
    from shadowgt.pipeline import FrameRenderer, FrameStatus
    from shadowgt.footage.reference import footage_for
    from shadowgt.footage.store import FootageStore
    from shadowgt.plan import plan_frames
    from shadowgt.povray import PovrayRunner

    _set(conn, preview_id, status="running", started_at=utc_now_iso())
    s = get_settings()
    t0 = time.monotonic()
    try:
        prune_old_previews(s.data_dir)
        store = preview_store(s.data_dir, preview_id)
        request = JobRequest.model_validate(json.loads(store.request_path.read_text(encoding="utf-8")))
        index = int(state["frame_index"])
        # A footage-timed request plans its footage's frames; the preview's camera is scaled, so no size check.
        footage = footage_for(request, FootageStore(conn, s.data_dir), state.get("owner", ""), camera=False)
        plan = plan_frames(request, footage=footage and footage.info)
        if not 0 <= index < len(plan):
            raise ValueError(f"frame_index {index} is not among the {len(plan)} planned frames")
        one = plan.select(np.array([index]))
        if footage is not None:
            # The frame at its planned instant and no more: the preview draws its shadows over a backdrop
            # of its own (at the preview's size), never the job's footage overlays.
            request = JobRequest.model_validate({**request.model_dump(mode="json"),
                                                 "time": {"instants": [one.times_utc[0].isoformat()]}})
        runner = PovrayRunner(povray=s.povray, timeout_s=s.povray_timeout_s, sandbox=s.sandbox)
        renderer = FrameRenderer(request, one, store, runner=runner, processes=1)
        [result] = renderer.render([0])
        render_s = time.monotonic() - t0
        if result.status is not FrameStatus.done:
            _set(conn, preview_id, status="failed", error=result.error or "the frame failed",
                 render_s=f"{render_s:.3f}", finished_at=utc_now_iso())
            return {"failed": result.error}
        with Image.open(store.frame_path(FileKind.image, 0)) as im:
            image = np.asarray(im.convert("RGB"))
        with Image.open(store.frame_path(FileKind.mask, 0)) as im:
            mask = np.asarray(im.convert("L"))
        atomic_write(store.root / OVERLAY_FILE, encode_png(overlay_png(image, mask)))
        if state.get("backdrop"):
            _backdrop(store, request, state["backdrop"], state.get("owner", ""), mask)
        frame = json.loads(state.get("frame") or "{}")
        frame["shadow_pixels"] = result.shadow_pixels
        _set(conn, preview_id, status="finished", frame=json.dumps(frame), render_s=f"{render_s:.3f}",
             finished_at=utc_now_iso(), error="")
        return {"render_s": render_s, "shadow_pixels": result.shadow_pixels}
    except Exception as e:  # the person waiting for the preview needs the reason, not a spinner
        log.exception("preview %s failed", preview_id)
        _set(conn, preview_id, status="failed", error=f"{type(e).__name__}: {e}"[:2000],
             render_s=f"{time.monotonic() - t0:.3f}", finished_at=utc_now_iso())
        return {"failed": str(e)}


def _backdrop(store, request, asset_id: str, owner: str, mask: np.ndarray) -> None:
    """The preview's shadows and the objects' outlines over the backdrop (a real frame of the camera)."""
    import shutil
    import tempfile

    from shadowgt.assets import AssetStore
    from worker.footage import backdrop_overlay, render_objects_mask

    path = AssetStore.in_data_dir(get_settings().data_dir).data_path(asset_id, owner)
    work = tempfile.mkdtemp(prefix=".objects-", dir=store.root)
    try:
        objects = render_objects_mask(request.model_dump(mode="json"), work)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    atomic_write(store.root / BACKDROP_OVERLAY_FILE, encode_png(backdrop_overlay(path, mask > 127, objects)))


def on_preview_failure(job, connection, exc_type, exc_value, traceback) -> None:
    """RQ failure callback (a timeout or a killed work horse): mark the preview failed."""
    preview_id = job.args[0]
    if connection.exists(preview_key(preview_id)):
        _set(connection, preview_id, status="failed", error=f"{exc_type.__name__}: {exc_value}"[:2000],
             finished_at=utc_now_iso())
        release_preview(connection, preview_id)
