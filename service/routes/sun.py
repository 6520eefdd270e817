"""``/v1/sun``: the sun for a place and time, synchronously."""

from __future__ import annotations

from fastapi import APIRouter

from service.auth import CallerDep
from service.body import SunBody, body_schema
from shadowgt.models import RequestFieldError
from service.responses import field_error_response
from service.schemas import BAD_BODY, SunFrame, SunRequest
from shadowgt.plan import plan_sun

router = APIRouter(prefix="/v1", tags=["sun"])
MAX_SUN_FRAMES = 100_000


@router.post("/sun", response_model=list[SunFrame], responses={**BAD_BODY, 422: {"description": "each error names its field"},
                                                                   401: {"description": "an API key is required"}},
            openapi_extra=body_schema(SunRequest))
def sun(body: SunBody, owner: CallerDep) -> list[dict]:
    """The frame table's time and sun columns for a place and time; nothing is rendered."""
    try:
        plan = plan_sun(body.location, body.time_range, max_frames=MAX_SUN_FRAMES)
    except RequestFieldError as e:
        raise field_error_response(e)
    return [plan.row(i) for i in range(len(plan))]
