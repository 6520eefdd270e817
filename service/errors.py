"""How the API answers errors: one handler for each kind of exception, each in FastAPI's shapes.

A validation error is a 422 whose ``detail`` names each field (``loc``) and says why (``msg``),
never pydantic's internals; an unknown or another key's object a 404; Redis or the data
directory unavailable a 503; a limit reached a 429 naming the setting. A 5xx is never a bug's
traceback.
"""

from __future__ import annotations

import json
import math
import re

import redis
from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.responses import insufficient_storage_body

from shadowgt.assets import AssetError
from shadowgt.errors import InsufficientStorage, JobNotFound, StorageError
from shadowgt.request.error_text import plain_errors
from shadowgt.quota import is_disk_full
from shadowgt.settings import MAX_ERROR_INPUT_CHARS, MAX_ERRORS_REPORTED
from shadowgt.task import TaskLimitReached


def input_excerpt(value, limit: int = MAX_ERROR_INPUT_CHARS):
    """What a 422 echoes of an offending input: a number, true, false or null as it is (NaN and
    the infinities as text, which JSON cannot carry), anything else as at most ``limit``
    characters of its JSON text."""
    if value is None or isinstance(value, (bool, int)):
        return value if not isinstance(value, int) or abs(value) < 10 ** 30 else _clip(str(value), limit)
    if isinstance(value, float):
        return value if math.isfinite(value) else json.dumps(value)
    if isinstance(value, str):
        return _clip(value, limit)
    try:
        text = json.dumps(value, default=str, ensure_ascii=False)
    except (TypeError, ValueError, RecursionError):
        text = repr(value)
    return _clip(text, limit)


def _clip(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[: limit - 1] + "…"


def validation_errors(exc: RequestValidationError) -> list[dict]:
    """The 422's ``detail``: each error's loc, msg, type and an excerpt of its input, in the contract's
    field paths and plain words (:func:`shadowgt.request.error_text.plain_errors`)."""
    out = []
    errors = plain_errors(exc.errors())
    for err in errors[:MAX_ERRORS_REPORTED]:
        err["loc"] = list(err["loc"])
        err.pop("url", None)
        if "input" in err:
            err["input"] = input_excerpt(err["input"])
        out.append(err)
    if len(errors) > MAX_ERRORS_REPORTED:
        out.append({"type": "too_many_errors", "loc": ["body"],
                    "msg": f"{len(errors) - MAX_ERRORS_REPORTED} more errors not listed (the first {MAX_ERRORS_REPORTED} are)"})
    return out


def allowed_methods(app: FastAPI, path: str) -> list[str]:
    """Every method the OpenAPI schema documents for ``path``."""
    patterns = getattr(app.state, "path_patterns", None)
    if patterns is None:
        patterns = []
        for template, ops in app.openapi().get("paths", {}).items():
            rx = re.compile("^" + re.sub(r"\\\{[^/]+?\\\}", "[^/]+", re.escape(template)) + "$")
            patterns.append((rx, sorted(m.upper() for m in ops)))
        app.state.path_patterns = patterns
    out: set[str] = set()
    for rx, methods in patterns:
        if rx.match(path):
            out.update(methods)
    return sorted(out)


async def _invalid(request: Request, exc: RequestValidationError):
    return JSONResponse({"detail": jsonable_encoder(validation_errors(exc))}, status_code=422)


async def _http(request: Request, exc: StarletteHTTPException):
    headers = dict(exc.headers or {})
    if exc.status_code == 405:
        # Starlette lists only the first matching route's methods; a path served by
        # several routes (GET and POST /v1/jobs) must list them all.
        methods = allowed_methods(request.app, request.url.path)
        if methods:
            headers["Allow"] = ", ".join(methods)
    return JSONResponse({"detail": exc.detail}, status_code=exc.status_code, headers=headers)


async def _not_found(request: Request, exc: JobNotFound):
    return JSONResponse({"detail": "not found"}, status_code=404)


async def _bad_asset(request: Request, exc: AssetError):
    return JSONResponse({"detail": [{"type": "value_error", "loc": ["body", *exc.loc], "msg": exc.msg}]},
                        status_code=exc.status)


async def _redis_down(request: Request, exc: redis.RedisError):
    return JSONResponse({"detail": f"the job store (Redis) is unavailable: {type(exc).__name__}"}, status_code=503,
                        headers={"Retry-After": "5"})


async def _limit(request: Request, exc: TaskLimitReached):
    # 429, naming the setting that bounds it (the body's loc), as a 422 names a field.
    return JSONResponse({"detail": [{"type": "limit", "loc": ["settings", exc.setting], "msg": str(exc)}]},
                        status_code=429, headers={"Retry-After": "10"})


async def _no_room(request: Request, exc: InsufficientStorage):
    return JSONResponse(insufficient_storage_body(exc), status_code=507)


async def _storage(request: Request, exc: StorageError):
    if is_disk_full(exc.__cause__):  # a full disk is the 507 the docs promise, wherever it is met
        return JSONResponse(insufficient_storage_body(InsufficientStorage("data_dir", str(exc))), status_code=507)
    return JSONResponse({"detail": f"the data directory is unavailable: {exc}"}, status_code=503)


HANDLERS = {RequestValidationError: _invalid, StarletteHTTPException: _http, JobNotFound: _not_found,
            AssetError: _bad_asset, redis.RedisError: _redis_down, TaskLimitReached: _limit,
            InsufficientStorage: _no_room, StorageError: _storage}


def add_exception_handlers(app: FastAPI) -> None:
    for exc, handler in HANDLERS.items():
        app.add_exception_handler(exc, handler)
