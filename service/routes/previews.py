"""``/v1/previews``: render one frame of a request now, to check camera and sun before a job.

The API never runs POV-Ray: a preview is a one-frame RQ job on the preview queue
(workers take it before any job chunk), rendered small (the request's aspect,
at most 512 px a side) with images on. See ``shadowgt/preview.py`` for the files
and the Redis state.
"""

from __future__ import annotations

import json

from fastapi import APIRouter, status
from fastapi.responses import FileResponse
from pydantic import ValidationError
from rq.job import Callback

from service.auth import CallerDep
from service.body import PreviewBody, body_schema
from service.deps import DataDirDep, QueueDep, SettingsDep
from shadowgt.errors import JobNotFound
from shadowgt.assets import AssetStore
from shadowgt.request import JobRequest, RequestFieldError, check_assets
from shadowgt.queue import is_job_id, new_job_id, utc_now_iso
from service.responses import field_error_response
from service.schemas import BAD_BODY, PreviewAccepted, PreviewCreate, PreviewPublic
from shadowgt.store import FileKind
from shadowgt.footage.reference import footage_for
from shadowgt.footage.store import FootageStore
from shadowgt.plan import plan_frames
from shadowgt import asset_claims
from shadowgt.assets import AssetNotFound, AssetStore, is_asset_id, referenced_assets
from shadowgt.timezones import request_warnings
from shadowgt.preview import (
    BACKDROP_OVERLAY_FILE,
    OVERLAY_FILE,
    PREVIEW_JOB_TIMEOUT_S,
    PREVIEW_TTL_S,
    preview_image_size,
    preview_key,
    preview_store,
    reserve_preview,
)

router = APIRouter(prefix="/v1/previews", tags=["previews"])

NOT_FOUND = {404: {"description": "no preview with that id (or it expired, is another key's, or the file is not rendered yet)"},
             401: {"description": "an API key is required (when the service has keys)"}}
UNAVAILABLE = {503: {"description": "Redis is unreachable; the reason is in the body"}}
INVALID = {**BAD_BODY, 422: {"description": "the request or frame_index is not valid: each error names its field"},
           401: {"description": "an API key is required (when the service has keys)"},
           429: {"description": "this key has max_active_previews_per_key previews queued or running"}}


def _invalid(loc: tuple, msg: str):
    return field_error_response(RequestFieldError(loc, msg))


def _urls(preview_id: str) -> dict:
    base = f"/v1/previews/{preview_id}"
    return {"image_url": f"{base}/image.png", "mask_url": f"{base}/mask.png", "overlay_url": f"{base}/{OVERLAY_FILE}"}


def _check_backdrop(data_root, asset_id: str, owner: str, width_px: int, height_px: int) -> None:
    """The backdrop must be one of this caller's image assets, the camera's size; else 422 naming it."""
    if not is_asset_id(asset_id):
        raise _invalid(("backdrop",), "must be an asset id (64 hex digits) from POST /v1/assets")
    try:
        info = AssetStore.in_data_dir(data_root).get(asset_id, owner)
    except AssetNotFound:
        raise _invalid(("backdrop",), "no such asset (upload the frame with POST /v1/assets first)") from None
    if info.kind != "image":
        raise _invalid(("backdrop",), f"asset {asset_id[:12]}… is a {info.kind}, not an image")
    if (info.width_px, info.height_px) != (width_px, height_px):
        raise _invalid(("backdrop",), f"the image is {info.width_px}×{info.height_px} px; the camera is "
                                      f"{width_px}×{height_px} px (a backdrop is a frame of that camera)")


@router.post("", status_code=status.HTTP_202_ACCEPTED, response_model=PreviewAccepted,
             responses={**INVALID, **UNAVAILABLE}, openapi_extra=body_schema(PreviewCreate))
def create_preview(body: PreviewBody, queue: QueueDep, data: DataDirDep, owner: CallerDep,
                   settings: SettingsDep) -> PreviewAccepted:
    """Validate a job request, pick one planned frame and enqueue a small render of it."""
    try:
        check_assets(body.request, AssetStore.in_data_dir(data.root), owner)  # meshes and textures exist for this key
        footage = footage_for(body.request, FootageStore(queue.redis, data.root), owner)
        plan = plan_frames(body.request, footage=footage and footage.info)
    except RequestFieldError as e:
        raise _invalid(("request", *e.loc), e.msg)
    n = len(plan)
    if n == 0:
        raise _invalid(("frame_index",), "the request plans no frames (the range, window or night leave none)")
    if not 0 <= body.frame_index < n:
        raise _invalid(("frame_index",), f"must be a planned frame, from 0 to {n - 1}")
    if body.backdrop is not None:
        _check_backdrop(data.root, body.backdrop, owner, body.request.camera.width_px, body.request.camera.height_px)
    used = referenced_assets(body.request) | ({body.backdrop} if body.backdrop else set())
    asset_claims.touch(queue.redis, owner, used)  # their retention starts again
    first = plan.times_utc[0].to_pydatetime()
    warnings = [{**w, "loc": ["request", *w["loc"]]} for w in request_warnings(body.request, first)]
    request_json = body.request.model_dump(mode="json")
    w, h = preview_image_size(body.request.camera.width_px, body.request.camera.height_px)
    sx, sy = w / body.request.camera.width_px, h / body.request.camera.height_px
    request_json["camera"].update(width_px=w, height_px=h)
    intr = request_json["camera"].get("intrinsics")
    if intr:
        # A calibrated camera keeps its framing at the preview's size: pixels scale with it.
        request_json["camera"]["intrinsics"] = {"fx_px": intr["fx_px"] * sx, "fy_px": intr["fy_px"] * sy,
                                                "cx_px": intr["cx_px"] * sx, "cy_px": intr["cy_px"] * sy}
    request_json["output"]["images"] = True
    try:
        JobRequest.model_validate(request_json)  # the small request is still a valid request
    except ValidationError as e:
        # The camera bounds do not change with the scale, so this is rounding at a bound: still a 422.
        first = e.errors()[0]
        raise _invalid(("request", *first["loc"]), f"at the preview's size ({w} × {h} px): {first['msg']}") from None
    preview_id = new_job_id()
    # Counted before anything is stored: over the key's limit, nothing is written (429).
    reserve_preview(queue.redis, owner, preview_id, settings.max_active_previews_per_key)
    store = preview_store(data.root, preview_id)
    store.write_request(request_json)
    key = preview_key(preview_id)
    pipe = queue.redis.pipeline()
    pipe.hset(key, mapping={
        "status": "queued", "frame_index": body.frame_index, "frame": json.dumps(plan.row(body.frame_index)),
        "created_at": utc_now_iso(), "width_px": w, "height_px": h, "error": "", "render_s": "", "owner": owner,
        "backdrop": body.backdrop or "", "warnings": json.dumps(warnings),
    })
    pipe.expire(key, PREVIEW_TTL_S)
    pipe.execute()
    queue.preview_queue.enqueue(
        "worker.preview.render_preview",
        preview_id,
        job_id=f"preview-{preview_id}",
        job_timeout=PREVIEW_JOB_TIMEOUT_S,
        result_ttl=600,
        failure_ttl=PREVIEW_TTL_S,
        on_failure=Callback("worker.preview.on_preview_failure"),
    )
    return PreviewAccepted(id=preview_id, status_url=f"/v1/previews/{preview_id}", warnings=warnings)


def _state(queue, preview_id: str, owner: str) -> dict:
    """The preview's state, if it exists and belongs to ``owner`` (as jobs do); else 404."""
    h = queue.redis.hgetall(preview_key(preview_id)) if is_job_id(preview_id) else {}
    st = {k.decode(): v.decode() for k, v in h.items()}
    if not st or st.get("owner", "") != owner:
        raise JobNotFound(preview_id)
    return st


@router.get("/{preview_id}", response_model=PreviewPublic, responses={**NOT_FOUND, **UNAVAILABLE})
def get_preview(preview_id: str, queue: QueueDep, owner: CallerDep) -> PreviewPublic:
    """A preview's status; the image, mask and overlay URLs once it has finished."""
    st = _state(queue, preview_id, owner)
    done = st.get("status") == "finished"
    urls = _urls(preview_id) if done else {"image_url": None, "mask_url": None, "overlay_url": None}
    backdrop_url = f"/v1/previews/{preview_id}/{BACKDROP_OVERLAY_FILE}" if done and st.get("backdrop") else None
    return PreviewPublic(
        id=preview_id,
        status=st.get("status", "queued"),
        error=st.get("error") or None,
        frame=json.loads(st.get("frame") or "{}"),
        render_s=float(st["render_s"]) if st.get("render_s") else None,
        width_px=int(st.get("width_px") or 0),
        height_px=int(st.get("height_px") or 0),
        backdrop_overlay_url=backdrop_url,
        warnings=json.loads(st.get("warnings") or "[]"),
        **urls,
    )


FILES = {"image.png": FileKind.image, "mask.png": FileKind.mask, "shadowless.png": FileKind.shadowless}


@router.get("/{preview_id}/{name}", response_class=FileResponse,
            responses={**NOT_FOUND, **UNAVAILABLE, 200: {"content": {"image/png": {}}, "description": "the PNG"}})
def preview_file(preview_id: str, name: str, queue: QueueDep, data: DataDirDep, owner: CallerDep):
    """The preview's ``image.png``, ``mask.png``, ``overlay.png`` (the image with the mask in red) or ``shadowless.png``."""
    _state(queue, preview_id, owner)
    store = preview_store(data.root, preview_id)
    if name in (OVERLAY_FILE, BACKDROP_OVERLAY_FILE):
        path = store.root / name
    elif name in FILES:
        path = store.frame_path(FILES[name], 0)
    else:
        raise JobNotFound(f"no file {name!r}")
    if not path.is_file():
        raise JobNotFound("not rendered (yet)")
    return FileResponse(path, media_type="image/png")
