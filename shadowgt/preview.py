"""Lab previews: one frame of a request, rendered right away on the fast queue.

The API (``service/routes/previews.py``) validates the request, shrinks its
image (same aspect, at most :data:`PREVIEW_MAX_SIDE_PX` a side), writes it to
``SHADOWGT_DATA_DIR/previews/<id>/request.json`` and records the preview in
Redis; ``worker.preview.render_preview`` then runs on ``PREVIEW_QUEUE`` (workers listen on
it before the render queue). It renders the one chosen frame with
:class:`~shadowgt.pipeline.FrameRenderer` on a one-frame plan and writes, in the
preview's folder::

    images/000000.png       rendered with shadows
    shadowless/000000.png   rendered without shadows
    masks/000000.png        the cast-shadow mask
    overlay.png             the image with the mask tinted red
    backdrop-overlay.png    with a backdrop image asset: the real frame, shadows tinted, objects outlined

State (Redis hash ``shadowgt:preview:<id>``, expiring after
:data:`PREVIEW_TTL_S`): ``status`` (queued, running, finished, failed),
``frame_index``, ``frame`` (the frame-table row, JSON), ``error``,
``render_s``, ``created_at``, ``finished_at``, ``width_px``, ``height_px``, ``backdrop`` (an
asset id or empty), ``warnings`` (JSON) and ``owner``
(the API key's owner id, as for jobs: another key's preview answers 404).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import redis

from shadowgt.queue import is_job_id
from shadowgt.store import FrameStore, prune_old_folders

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
BACKDROP_OVERLAY_FILE = "backdrop-overlay.png"
"""With a backdrop: the real frame (shrunk to the preview's size) with the shadows tinted and the objects outlined."""


def preview_key(preview_id: str) -> str:
    return PREVIEW_KEY_PREFIX + preview_id


def active_previews_key(owner: str) -> str:
    """Set of ``owner``'s queued or running preview ids (``max_active_previews_per_key`` bounds it)."""
    return f"shadowgt:previews:active:{owner or 'open'}"


def reserve_preview(conn: redis.Redis, owner: str, preview_id: str, limit: int) -> None:
    """Count a new preview against ``owner``'s limit; TaskLimitReached (429) when it is full."""
    from shadowgt.task import reserve_slot

    def active(pid: str) -> bool:
        return (conn.hget(preview_key(pid), "status") or b"").decode() in ("queued", "running")

    reserve_slot(conn, active_previews_key(owner), preview_id, limit, is_active=active, what="previews",
                 setting="max_active_previews_per_key")


def release_preview(conn: redis.Redis, preview_id: str) -> None:
    """The preview ended: its slot is free."""
    owner = (conn.hget(preview_key(preview_id), "owner") or b"").decode()
    conn.srem(active_previews_key(owner), preview_id)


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
    return prune_old_folders(previews_root(data_dir), max_age_s, is_job_id)


def set_preview_state(conn: redis.Redis, preview_id: str, **fields) -> None:
    key = preview_key(preview_id)
    pipe = conn.pipeline()
    pipe.hset(key, mapping={k: ("" if v is None else v) for k, v in fields.items()})
    pipe.expire(key, PREVIEW_TTL_S)
    pipe.execute()
