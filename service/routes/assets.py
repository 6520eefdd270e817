"""``/v1/assets``: upload meshes and images that requests refer to by id.

``POST /v1/assets`` (multipart, one part ``file``) answers 201 with the
asset's description, or 200 when this caller stored the same bytes before;
``GET /v1/assets/{id}`` gives the same description. The body is bounded by
``max_asset_bytes`` before it is read (``service.auth.BodyGuard``). Bytes
already stored (by this key or another) are not parsed again. Otherwise the
file is parsed off the API's interpreter, in a bounded process
(:func:`shadowgt.assets.parse_asset_bounded`: CPU, memory and wall-clock
limits; a mesh's declared triangles and glTF node instances are counted before
trimesh reads it), at most :data:`PARSES_PER_KEY` at once for one key (429
over that) and ``ASSET_PARSES_AT_ONCE`` in all (503). What a key keeps is
bounded (``max_assets_per_key``, ``max_asset_bytes_per_key``) and counted to
its quota; the disk's free space is checked (507 for each,
:mod:`shadowgt.asset_claims`). See :mod:`shadowgt.assets`.
"""

from __future__ import annotations

import hashlib
import threading
from collections import Counter

from fastapi import APIRouter, File, HTTPException, Response, UploadFile, status
from starlette.concurrency import run_in_threadpool

from service.auth import CallerDep
from service.deps import DataDirDep, QueueDep, SettingsDep
from service.responses import STORAGE
from service.schemas import BAD_BODY, AssetPublic
from shadowgt import asset_claims as claims
from shadowgt import settings as cfg
from shadowgt.assets import AssetError, AssetInfo, AssetStore, parse_asset_bounded
from shadowgt.quota import check_room

router = APIRouter(prefix="/v1/assets", tags=["assets"])

PARSES_PER_KEY = 2
"""Uploads of one key parsed at once; more answer 429 (a parse holds a thread and a bounded process)."""

_in_flight: Counter[str] = Counter()
_lock = threading.Lock()
_parses = threading.BoundedSemaphore(cfg.ASSET_PARSES_AT_ONCE)

NOT_FOUND = {404: {"description": "no asset with that id (or it is another key's)"},
             401: {"description": "an API key is required (when the service has keys)"}}
UPLOAD = {**BAD_BODY, **NOT_FOUND,
          200: {"model": AssetPublic, "description": "this caller stored the same bytes before: the stored asset"},
          413: {"description": "the file is over max_asset_bytes (SHADOWGT_MAX_ASSET_BYTES), a mesh over "
                               "max_mesh_triangles or its glTF over max_glb_node_instances node instances or "
                               "max_glb_accessor_bytes (counted before parsing), an image over the pixel limit, or "
                               "a file whose parse reached its CPU, memory or time limit"},
          422: {"description": "the file is not a mesh (OBJ, PLY, STL, OFF, GLB) nor an image (PNG, JPEG), is "
                               "truncated or corrupt, has no triangles or non-finite vertices; names `file`"},
          429: {"description": f"this key already has {PARSES_PER_KEY} uploads being parsed"},
          503: {"description": f"the API is parsing {cfg.ASSET_PARSES_AT_ONCE} uploads (all keys); retry"},
          507: {"description": STORAGE[507]["description"] + "; or the key keeps max_assets_per_key assets or "
                               "max_asset_bytes_per_key bytes of them (`loc` names the setting)"}}


def _bad(msg: str, code: int = 422) -> HTTPException:
    return HTTPException(status_code=code, detail=[{"type": "value_error", "loc": ["body", "file"], "msg": msg}])


def _parse_slot(owner: str):
    """Take a parse slot for ``owner`` (429 or 503 when none is free); returns the release."""
    with _lock:
        if _in_flight[owner] >= PARSES_PER_KEY:
            raise HTTPException(status_code=429, detail=f"{PARSES_PER_KEY} uploads of this key are being parsed; "
                                                        "retry when one has answered", headers={"Retry-After": "2"})
        if not _parses.acquire(blocking=False):
            raise HTTPException(status_code=503, detail=f"the API is parsing {cfg.ASSET_PARSES_AT_ONCE} uploads; "
                                                        "retry shortly", headers={"Retry-After": "2"})
        _in_flight[owner] += 1

    def release() -> None:
        with _lock:
            _parses.release()
            _in_flight[owner] -= 1
            if _in_flight[owner] <= 0:
                del _in_flight[owner]

    return release


@router.post("", status_code=status.HTTP_201_CREATED, response_model=AssetPublic, response_model_exclude_none=True,
             responses=UPLOAD)
async def create_asset(response: Response, owner: CallerDep, data: DataDirDep, settings: SettingsDep,
                       queue: QueueDep,
                       file: UploadFile = File(description="a mesh (OBJ, PLY, STL, OFF, binary glTF) or an image "
                                                           "(PNG, JPEG)")) -> dict:
    """Store an uploaded mesh or image by content; its id is the SHA-256 of the bytes."""
    blob = await file.read(settings.max_asset_bytes + 1)
    if len(blob) > settings.max_asset_bytes:
        raise _bad(f"the file is over the limit of {settings.max_asset_bytes} bytes (max_asset_bytes)", 413)
    if not blob:
        raise _bad("the file is empty")
    store = AssetStore.in_data_dir(data.root)
    bounds = {"max_assets": settings.max_assets_per_key, "max_asset_bytes": settings.max_asset_bytes_per_key}
    claim_bounds = {**bounds, "quota_bytes": settings.quota_bytes_per_key}
    digest = await run_in_threadpool(lambda: hashlib.sha256(blob).hexdigest())

    def known() -> tuple[AssetInfo, bool] | None:
        # The same bytes are stored (by this key or another): nothing to parse.
        if not (store.folder(digest) / "info.json").is_file():
            return None
        if not claims.has_claim(queue.redis, owner, digest):
            claims.check_bounds(queue.redis, owner, store.stored_bytes(digest), **bounds)
            check_room(queue.redis, owner, data.root, quota_bytes=settings.quota_bytes_per_key,
                       min_free_disk_bytes=0, incoming_bytes=store.stored_bytes(digest), what="this asset")
        info, new = store.add_owner(digest, owner)
        try:
            claims.claim(queue.redis, owner, digest, store.stored_bytes(digest), **claim_bounds)
        except BaseException:
            if new:
                store.release(digest, owner)
            raise
        return info, new

    def room() -> None:
        # Before the parse, from the upload's size; claim() decides again from the stored size.
        claims.check_bounds(queue.redis, owner, len(blob), **bounds)
        check_room(queue.redis, owner, data.root, quota_bytes=settings.quota_bytes_per_key,
                   min_free_disk_bytes=settings.min_free_disk_bytes, incoming_bytes=len(blob), what="this asset")

    got = await run_in_threadpool(known)
    if got is None:
        await run_in_threadpool(room)
        release = _parse_slot(owner)
        try:
            parsed = await run_in_threadpool(parse_asset_bounded, blob, file.filename,
                                             max_triangles=settings.max_mesh_triangles,
                                             cpu_s=settings.asset_parse_cpu_s,
                                             memory_bytes=settings.asset_parse_memory_bytes,
                                             timeout_s=settings.asset_parse_timeout_s)
        except AssetError as e:
            raise _bad(e.msg, e.status) from None
        finally:
            release()

        def keep() -> tuple[AssetInfo, bool]:
            info, new = store.put(parsed, blob, owner)
            try:
                claims.claim(queue.redis, owner, info.id, store.stored_bytes(info.id), **claim_bounds)
            except BaseException:
                if new:
                    store.release(info.id, owner)
                raise
            return info, new

        got = await run_in_threadpool(keep)
    info, new = got
    if settings.asset_retention_days:
        queue.schedule_sweep(settings.sweep_interval_s)
    if not new:
        response.status_code = status.HTTP_200_OK
    return info.public()


@router.get("/{asset_id}", response_model=AssetPublic, response_model_exclude_none=True, responses=NOT_FOUND)
def get_asset(asset_id: str, owner: CallerDep, data: DataDirDep) -> dict:
    """An asset's description: kind, format, and a mesh's counts and bounds or an image's size."""
    return AssetStore.in_data_dir(data.root).get(asset_id, owner).public()
