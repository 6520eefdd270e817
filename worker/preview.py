"""Lab previews: render one frame of a request right away, on the fast queue.

The API (``service/routes/previews.py``) validates the request, shrinks its
image (same aspect, at most :data:`PREVIEW_MAX_SIDE_PX` a side), writes it to
``SHADOWGT_DATA_DIR/previews/<id>/request.json`` and records the preview in
Redis; :func:`render_preview` then runs on ``PREVIEW_QUEUE`` (workers listen on
it before the render queue). It renders the one chosen frame with
:class:`~worker.pipeline.FrameRenderer` on a one-frame plan and writes, in the
preview's folder::

    images/000000.png       rendered with shadows
    shadowless/000000.png   rendered without shadows
    masks/000000.png        the cast-shadow mask
    overlay.png             the image with the mask tinted red

State (Redis hash ``shadowgt:preview:<id>``, expiring after
:data:`PREVIEW_TTL_S`): ``status`` (queued, running, finished, failed),
``frame_index``, ``frame`` (the frame-table row, JSON), ``error``,
``render_s``, ``created_at``, ``finished_at``, ``width_px``, ``height_px`` and ``owner``
(the API key's owner id, as for jobs: another key's preview answers 404).
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from pathlib import Path

import numpy as np
import redis
from PIL import Image

from service.queue import is_job_id, utc_now_iso
from service.settings import get_settings
from service.store import FileKind, FrameStore, atomic_write
from worker.mask import encode_png

log = logging.getLogger("shadowgt.preview")

PREVIEW_KEY_PREFIX = "shadowgt:preview:"
PREVIEW_TTL_S = 86400
"""How long a preview's state (and, pruned lazily, its files) is kept: one day."""
PREVIEW_MAX_SIDE_PX = 512
"""A preview is rendered with its longer side at most this many pixels (the request's aspect kept)."""
PREVIEW_JOB_TIMEOUT_S = 300
"""RQ's limit for one preview render."""
OVERLAY_COLOR = (255, 0, 0)
OVERLAY_ALPHA = 0.55
"""How strongly the mask's red covers the image in ``overlay.png``."""
OVERLAY_FILE = "overlay.png"


def preview_key(preview_id: str) -> str:
    return PREVIEW_KEY_PREFIX + preview_id


def previews_root(data_dir: Path | str) -> Path:
    return Path(data_dir) / "previews"


def preview_store(data_dir: Path | str, preview_id: str) -> FrameStore:
    if not is_job_id(preview_id):
        raise ValueError("not a preview id")
    return FrameStore(previews_root(data_dir) / preview_id)


def preview_image_size(width_px: int, height_px: int, max_side_px: int = PREVIEW_MAX_SIDE_PX) -> tuple[int, int]:
    """The preview's image size: the request's aspect, the longer side at most ``max_side_px``."""
    scale = min(1.0, max_side_px / max(width_px, height_px))
    if scale >= 1.0:
        return width_px, height_px
    return max(1, round(width_px * scale)), max(1, round(height_px * scale))


def overlay_png(image_rgb: np.ndarray, mask: np.ndarray, *, color=OVERLAY_COLOR, alpha: float = OVERLAY_ALPHA) -> np.ndarray:
    """The image with the cast-shadow mask tinted: ``(H, W, 3)`` uint8."""
    img = image_rgb[..., :3].astype(np.float32)
    m = (mask > 0)[..., None]
    tinted = img * (1.0 - alpha) + np.asarray(color, np.float32) * alpha
    return np.where(m, tinted, img).round().clip(0, 255).astype(np.uint8)


def prune_old_previews(data_dir: Path | str, max_age_s: float = PREVIEW_TTL_S) -> int:
    """Remove preview folders older than ``max_age_s`` (their Redis state has expired); how many."""
    root = previews_root(data_dir)
    if not root.is_dir():
        return 0
    now = time.time()
    removed = 0
    for d in root.iterdir():
        try:
            if d.is_dir() and is_job_id(d.name) and now - d.stat().st_mtime > max_age_s:
                shutil.rmtree(d, ignore_errors=True)
                removed += 1
        except OSError:
            continue
    return removed


def _connection() -> redis.Redis:
    from rq import get_current_job

    job = get_current_job()
    return job.connection if job is not None else redis.Redis.from_url(get_settings().redis_url)


def _set(conn: redis.Redis, preview_id: str, **fields) -> None:
    key = preview_key(preview_id)
    pipe = conn.pipeline()
    pipe.hset(key, mapping={k: ("" if v is None else v) for k, v in fields.items()})
    pipe.expire(key, PREVIEW_TTL_S)
    pipe.execute()


def render_preview(preview_id: str) -> dict:
    """RQ entry point: render the preview's one frame and its overlay."""
    from service.models import JobRequest
    from worker.pipeline import FrameRenderer, FrameStatus
    from worker.plan import plan_frames
    from worker.render import PovrayRunner

    conn = _connection()
    key = preview_key(preview_id)
    state = {k.decode(): v.decode() for k, v in conn.hgetall(key).items()}
    if not state:
        return {"skipped": "expired"}
    _set(conn, preview_id, status="running", started_at=utc_now_iso())
    s = get_settings()
    t0 = time.monotonic()
    try:
        prune_old_previews(s.data_dir)
        store = preview_store(s.data_dir, preview_id)
        request = JobRequest.model_validate(json.loads(store.request_path.read_text(encoding="utf-8")))
        index = int(state["frame_index"])
        plan = plan_frames(request)
        if not 0 <= index < len(plan):
            raise ValueError(f"frame_index {index} is not among the {len(plan)} planned frames")
        one = plan.select(np.array([index]))
        runner = PovrayRunner(povray=s.povray, timeout_s=s.povray_timeout_s)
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


def on_preview_failure(job, connection, exc_type, exc_value, traceback) -> None:
    """RQ failure callback (a timeout or a killed work horse): mark the preview failed."""
    preview_id = job.args[0]
    if connection.exists(preview_key(preview_id)):
        _set(connection, preview_id, status="failed", error=f"{exc_type.__name__}: {exc_value}"[:2000],
             finished_at=utc_now_iso())
