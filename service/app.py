"""The FastAPI app factory."""

from __future__ import annotations

from fastapi import Depends, FastAPI
from fastapi.staticfiles import StaticFiles

from service.auth import BodyGuard, parse_keys
from service.body import BODY_MODELS, add_body_schemas
from service.deps import make_redis, single_query_values
from service.errors import add_exception_handlers
from service.openapi import add_links, document_common_answers
from service.params import strict_parameters
from shadowgt.queue import JobQueue
from service.responses import field_error_response  # noqa: F401  (kept importable from here)
from service.routes import assets, calibrations, evaluate, health, jobs, lab, previews, sun
from service.routes import camera_poses, fits, footage, footage_inputs, timezone
from service.routes import guide
from shadowgt.settings import Settings, get_settings
from shadowgt.store import DataDir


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
        # One rule for query, path and form values on every route (service/params.py).
        dependencies=[Depends(single_query_values),
                      Depends(strict_parameters)],
    )
    app.state.settings = settings
    app.state.queue = JobQueue(make_redis(settings.redis_url), chunks_ahead=settings.chunks_ahead)
    app.state.data_dir = DataDir(settings.data_dir)
    app.state.api_keys = parse_keys(settings.api_keys)
    app.add_middleware(BodyGuard, settings=settings, api_keys=app.state.api_keys)

    add_exception_handlers(app)
    app.include_router(footage.router)  # before jobs: its /frames/{n}/footage-overlay.png is more specific
    app.include_router(footage_inputs.router)
    app.include_router(jobs.router)
    app.include_router(assets.router)
    app.include_router(evaluate.router)
    app.include_router(calibrations.router)
    app.include_router(fits.router)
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
        # see them as body parameters: their schemas are added here, once; so are the answers
        # no route's own code gives (the key, the body guard, Redis), and the links from an
        # answer to where its id is used next (service/openapi.py).
        if app.openapi_schema is None:
            doc = document_common_answers(add_body_schemas(default_openapi(), BODY_MODELS), app.routes)
            app.openapi_schema = add_links(doc)
        return app.openapi_schema

    app.openapi = openapi
    return app
