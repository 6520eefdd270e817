"""The FastAPI app factory."""

from __future__ import annotations

import json
import math
import re

import redis
from fastapi import Depends, FastAPI, HTTPException, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.auth import BodyGuard, parse_keys
from service.body import BODY_MODELS, add_body_schemas
from service.deps import make_redis, single_query_values
from shadowgt.assets import AssetError
from shadowgt.errors import JobNotFound, StorageError
from shadowgt.request.error_text import plain_errors
from shadowgt.queue import JobQueue
from service.responses import field_error_response  # noqa: F401  (kept importable from here)
from service.routes import assets, calibrations, evaluate, health, jobs, lab, previews, sun
from service.routes import camera_poses, footage, timezone
from service.routes import guide
from shadowgt.settings import MAX_ERROR_INPUT_CHARS, MAX_ERRORS_REPORTED, Settings, get_settings
from shadowgt.task import TaskLimitReached
from shadowgt.store import DataDir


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


def _validation_errors(exc: RequestValidationError) -> list[dict]:
    out = []
    errors = plain_errors(exc.errors())  # the contract's field paths and plain words (shadowgt/request/error_text.py)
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


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()
    if not settings.redis_url:
        raise RuntimeError("REDIS_URL is not set (shadowgt up starts a local redis-server and sets it)")
    app = FastAPI(
        title="shadowgt",
        version="1.0",
        description="Ground-truth data sets of shadows cast by static objects outdoors: jobs, frames, downloads.",
        docs_url=None,  # /docs and /redoc are served from vendored files (service/routes/lab.py): no CDN
        redoc_url=None,
        dependencies=[Depends(single_query_values)],
    )
    app.state.settings = settings
    app.state.queue = JobQueue(make_redis(settings.redis_url), chunks_ahead=settings.chunks_ahead)
    app.state.data_dir = DataDir(settings.data_dir)
    app.state.api_keys = parse_keys(settings.api_keys)
    app.add_middleware(BodyGuard, settings=settings, api_keys=app.state.api_keys)

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError):
        return JSONResponse({"detail": jsonable_encoder(_validation_errors(exc))}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException):
        headers = dict(exc.headers or {})
        if exc.status_code == 405:
            # Starlette lists only the first matching route's methods; a path served by
            # several routes (GET and POST /v1/jobs) must list them all.
            methods = allowed_methods(app, request.url.path)
            if methods:
                headers["Allow"] = ", ".join(methods)
        return JSONResponse({"detail": exc.detail}, status_code=exc.status_code, headers=headers)

    @app.exception_handler(JobNotFound)
    async def _not_found(request: Request, exc: JobNotFound):
        return JSONResponse({"detail": "not found"}, status_code=404)

    @app.exception_handler(AssetError)
    async def _bad_asset(request: Request, exc: AssetError):
        return JSONResponse({"detail": [{"type": "value_error", "loc": ["body", *exc.loc], "msg": exc.msg}]},
                            status_code=exc.status)

    @app.exception_handler(redis.RedisError)
    async def _redis_down(request: Request, exc: redis.RedisError):
        return JSONResponse({"detail": f"the job store (Redis) is unavailable: {type(exc).__name__}"}, status_code=503,
                            headers={"Retry-After": "5"})

    @app.exception_handler(TaskLimitReached)
    async def _limit(request: Request, exc: TaskLimitReached):
        # 429, naming the setting that bounds it (the body's loc), as a 422 names a field.
        return JSONResponse({"detail": [{"type": "limit", "loc": ["settings", exc.setting], "msg": str(exc)}]},
                            status_code=429, headers={"Retry-After": "10"})

    @app.exception_handler(StorageError)
    async def _storage(request: Request, exc: StorageError):
        return JSONResponse({"detail": f"the data directory is unavailable: {exc}"}, status_code=503)

    app.include_router(footage.router)  # before jobs: its /frames/{n}/footage-overlay.png is more specific
    app.include_router(jobs.router)
    app.include_router(assets.router)
    app.include_router(evaluate.router)
    app.include_router(calibrations.router)
    app.include_router(sun.router)
    app.include_router(health.router)
    app.include_router(previews.router)
    app.include_router(lab.router)
    app.include_router(camera_poses.router)
    app.include_router(timezone.router)
    app.include_router(guide.router)
    app.mount("/static", StaticFiles(directory=lab.STATIC_DIR), name="static")

    default_openapi = app.openapi

    def openapi() -> dict:
        # The JSON bodies are validated in the threadpool (service/body.py), so FastAPI does not
        # see them as body parameters: their schemas are added here, once.
        if app.openapi_schema is None:
            app.openapi_schema = add_body_schemas(default_openapi(), BODY_MODELS)
        return app.openapi_schema

    app.openapi = openapi
    return app
