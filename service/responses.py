"""HTTP shapes shared by the routers: a field error as FastAPI's own 422, storage refused as a 507."""

from __future__ import annotations

from fastapi import HTTPException

from shadowgt.errors import InsufficientStorage
from shadowgt.request import RequestFieldError

STORAGE = {507: {"description": "storage refused: the key's byte quota would be passed (`loc` names "
                                "`quota_bytes_per_key`) or the data directory is full or nearly full (`data_dir`)"}}
"""The OpenAPI answer of every route that stores files."""


def field_error_response(e: RequestFieldError) -> HTTPException:
    """A cross-field error as FastAPI's 422 shape, located at the field it names."""
    return HTTPException(status_code=422, detail=[{"type": "value_error", "loc": ["body", *e.loc], "msg": e.msg}])


def insufficient_storage_body(e: InsufficientStorage) -> dict:
    """A 507's body: FastAPI's error shape, ``loc`` naming the setting or the data directory."""
    return {"detail": [{"type": "insufficient_storage", "loc": [e.loc], "msg": e.msg}]}
