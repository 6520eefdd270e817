"""The FastAPI app factory."""

from __future__ import annotations

import re

import redis
from fastapi import FastAPI, HTTPException, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.auth import BodySizeLimit, parse_keys
from service.deps import make_redis
from shadowgt.assets import AssetError
from shadowgt.errors import JobNotFound, StorageError
from shadowgt.models import RequestFieldError
from shadowgt.queue import JobQueue
from service.responses import field_error_response  # noqa: F401  (kept importable from here)
from service.routes import assets, calibrations, evaluate, health, jobs, lab, previews, sun
from service.routes import camera_poses, footage, timezone
from shadowgt.settings import Settings, get_settings
from shadowgt.store import DataDir


def _validation_errors(exc: RequestValidationError) -> list[dict]:
    out = []
    for err in exc.errors():
        err = dict(err)
        inner = (err.get("ctx") or {}).get("error")
        if isinstance(inner, RequestFieldError):
            err["loc"] = [*err.get("loc", ()), *inner.loc]
            err["msg"] = inner.msg
        elif isinstance(err.get("msg"), str) and err["msg"].startswith("Value error, "):
            err["msg"] = err["msg"][len("Value error, "):]
        err.pop("ctx", None)
        err.pop("url", None)
        out.append(err)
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
    )
    app.state.settings = settings
    app.state.queue = JobQueue(make_redis(settings.redis_url))
    app.state.data_dir = DataDir(settings.data_dir)
    app.state.api_keys = parse_keys(settings.api_keys)
    # Multipart framing adds a little to the file itself.
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes,
                       path_limits={"/v1/assets": settings.max_asset_bytes + 64 * 1024})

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
    app.mount("/static", StaticFiles(directory=lab.STATIC_DIR), name="static")
    return app
