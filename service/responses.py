"""HTTP shapes shared by the routers: a field error as FastAPI's own 422."""

from __future__ import annotations

from fastapi import HTTPException

from shadowgt.models import RequestFieldError


def field_error_response(e: RequestFieldError) -> HTTPException:
    """A cross-field error as FastAPI's 422 shape, located at the field it names."""
    return HTTPException(status_code=422, detail=[{"type": "value_error", "loc": ["body", *e.loc], "msg": e.msg}])
