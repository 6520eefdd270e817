"""``/v1/assets``: upload meshes and images that requests refer to by id.

``POST /v1/assets`` (multipart, one part ``file``) answers 201 with the
asset's description, or 200 when this caller stored the same bytes before;
``GET /v1/assets/{id}`` gives the same description. Parsing (trimesh, Pillow)
runs in a worker thread, at most :data:`PARSES_PER_KEY` at once for one key
(429 over that), so the event loop keeps serving. See :mod:`shadowgt.assets`.
"""

from __future__ import annotations

import threading
from collections import Counter

from fastapi import APIRouter, File, HTTPException, Response, UploadFile, status
from starlette.concurrency import run_in_threadpool

from service.auth import CallerDep
from service.deps import DataDirDep, SettingsDep
from service.schemas import BAD_BODY, AssetPublic
from shadowgt.assets import AssetError, AssetStore, parse_asset

router = APIRouter(prefix="/v1/assets", tags=["assets"])

PARSES_PER_KEY = 2
"""Uploads of one key parsed at once; more answer 429 (a parse holds a thread and memory)."""

_in_flight: Counter[str] = Counter()
_lock = threading.Lock()

NOT_FOUND = {404: {"description": "no asset with that id (or it is another key's)"},
             401: {"description": "an API key is required (when the service has keys)"}}
UPLOAD = {**BAD_BODY, **NOT_FOUND,
          200: {"model": AssetPublic, "description": "this caller stored the same bytes before: the stored asset"},
          413: {"description": "the file is over max_asset_bytes (SHADOWGT_MAX_ASSET_BYTES), or a mesh over "
                               "max_mesh_triangles, or an image over the pixel limit"},
          422: {"description": "the file is not a mesh (OBJ, PLY, STL, OFF, GLB) nor an image (PNG, JPEG), is "
                               "truncated or corrupt, has no triangles or non-finite vertices; names `file`"},
          429: {"description": f"this key already has {PARSES_PER_KEY} uploads being parsed"}}


def _bad(msg: str, code: int = 422) -> HTTPException:
    return HTTPException(status_code=code, detail=[{"type": "value_error", "loc": ["body", "file"], "msg": msg}])


@router.post("", status_code=status.HTTP_201_CREATED, response_model=AssetPublic, response_model_exclude_none=True,
             responses=UPLOAD)
async def create_asset(response: Response, owner: CallerDep, data: DataDirDep, settings: SettingsDep,
                       file: UploadFile = File(description="a mesh (OBJ, PLY, STL, OFF, binary glTF) or an image "
                                                           "(PNG, JPEG)")) -> dict:
    """Store an uploaded mesh or image by content; its id is the SHA-256 of the bytes."""
    blob = await file.read(settings.max_asset_bytes + 1)
    if len(blob) > settings.max_asset_bytes:
        raise _bad(f"the file is over the limit of {settings.max_asset_bytes} bytes (max_asset_bytes)", 413)
    with _lock:
        if _in_flight[owner] >= PARSES_PER_KEY:
            raise HTTPException(status_code=429, detail=f"{PARSES_PER_KEY} uploads of this key are being parsed; "
                                                        "retry when one has answered", headers={"Retry-After": "2"})
        _in_flight[owner] += 1
    try:
        def work():
            parsed = parse_asset(blob, file.filename, max_triangles=settings.max_mesh_triangles)
            return AssetStore.in_data_dir(data.root).put(parsed, blob, owner)

        try:
            info, new = await run_in_threadpool(work)
        except AssetError as e:
            raise _bad(e.msg, e.status) from None
    finally:
        with _lock:
            _in_flight[owner] -= 1
            if _in_flight[owner] <= 0:
                del _in_flight[owner]
    if not new:
        response.status_code = status.HTTP_200_OK
    return info.public()


@router.get("/{asset_id}", response_model=AssetPublic, response_model_exclude_none=True, responses=NOT_FOUND)
def get_asset(asset_id: str, owner: CallerDep, data: DataDirDep) -> dict:
    """An asset's description: kind, format, and a mesh's counts and bounds or an image's size."""
    return AssetStore.in_data_dir(data.root).get(asset_id, owner).public()
