"""``GET /v1/timezone``: the IANA time zone at a point (timezonefinder's offline data)."""

from __future__ import annotations

from fastapi import APIRouter, Query
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool

from service.auth import CallerDep
from shadowgt.timezones import zone_at

router = APIRouter(prefix="/v1", tags=["sun"])


class TimezoneAnswer(BaseModel):
    timezone: str | None = Field(description="IANA name (nautical Etc/GMT±N at sea); null where none is known")
    latitude_deg: float
    longitude_deg: float


@router.get("/timezone", response_model=TimezoneAnswer,
            responses={401: {"description": "an API key is required (when the service has keys)"},
                       422: {"description": "latitude_deg or longitude_deg missing, not a number or out of range"}})
async def timezone_at(owner: CallerDep,
                      latitude_deg: float = Query(ge=-90.0, le=90.0, allow_inf_nan=False, description="degrees north"),
                      longitude_deg: float = Query(ge=-180.0, le=180.0, allow_inf_nan=False, description="degrees east")):
    """The time zone at a point, for ``location.timezone``."""
    name = await run_in_threadpool(zone_at, latitude_deg, longitude_deg)
    return TimezoneAnswer(timezone=name, latitude_deg=latitude_deg, longitude_deg=longitude_deg)
