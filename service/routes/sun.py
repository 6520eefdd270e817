"""``/v1/sun``: the sun for a place and time, synchronously."""

from __future__ import annotations

import json

from fastapi import APIRouter, Response

from service.auth import CallerDep
from service.body import SunBody, body_schema
from service.deps import DataDirDep, QueueDep
from shadowgt.footage.reference import footage_for
from shadowgt.footage.store import FootageStore
from shadowgt.request import RequestFieldError, first_instant, time_warnings
from service.responses import field_error_response
from service.schemas import BAD_BODY, SunFrame, SunRequest
from shadowgt.plan import plan_sun
from shadowgt.timezones import timezone_warnings

WARNINGS_HEADER = "X-Shadowgt-Warnings"
"""The answer is the frame table (a list, as in v1), so its warnings ride in this header (JSON, ASCII)."""

router = APIRouter(prefix="/v1", tags=["sun"])
MAX_SUN_FRAMES = 100_000


@router.post("/sun", response_model=list[SunFrame], responses={**BAD_BODY, 422: {"description": "each error names its field"},
                                                                   200: {"description": "the frame table", "headers": {
                                                                       WARNINGS_HEADER: {"description": "JSON list of warnings [{loc, msg, suggested}], when there are any",
                                                                                         "schema": {"type": "string"}}}},
                                                                   401: {"description": "an API key is required"},
                                                                   503: {"description": "Redis is unreachable (a "
                                                                                        "footage-timed time is looked up there)"}},
            openapi_extra=body_schema(SunRequest))
def sun(body: SunBody, owner: CallerDep, response: Response, queue: QueueDep, data: DataDirDep) -> list[dict]:
    """The frame table's time and sun columns for a place and time; nothing is rendered.

    Warnings (``[{"loc", "msg", "suggested"}]``: a time zone that does not match the
    coordinates) come in the ``X-Shadowgt-Warnings`` header as JSON, since the body is the v1 list.
    """
    try:
        footage = footage_for(body, FootageStore(queue.redis, data.root), owner, camera=False)
        plan = plan_sun(body.location, body.time_form, max_frames=MAX_SUN_FRAMES, footage=footage and footage.info)
    except RequestFieldError as e:
        raise field_error_response(e)
    first = plan.times_utc[0].to_pydatetime() if len(plan) else first_instant(body.location, body.time_form)
    warnings = [] if first is None else timezone_warnings(body.location, first)
    warnings += time_warnings(body.location, body.time_form)
    if warnings:
        response.headers[WARNINGS_HEADER] = json.dumps(warnings)
    return [plan.row(i) for i in range(len(plan))]
