"""The lab form: a plain page (``service/static/``) at ``/`` and ``/jobs/{id}``, and what it needs.

``/`` and ``/jobs/{id}`` return the same ``index.html``; the page reads the URL
(``/jobs/<id>`` or ``/?job=<id>``) so a job page can be bookmarked and
reloaded. Everything the page loads is served from ``/static`` (no network).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from zoneinfo import available_timezones

from fastapi import APIRouter
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse
from rq import Worker

from service.auth import CallerDep
from service.deps import QueueDep, SettingsDep
from service.schemas import EstimateRates

STATIC_DIR = Path(__file__).resolve().parent.parent / "static"
INDEX_HTML = STATIC_DIR / "index.html"

# How long a frame takes, for the form's estimate. Measured with `shadowgt worker`
# (default render processes) on a 2-core machine, cylinder scene, exact mask with
# images: 24 frames at 128x96 took 3.3 s, at 512x384 9.1 s, at 1024x768 22.2 s;
# a one-frame preview at 128x96 took 1.15 s. The page scales these by how long
# the preview took on the real workers, and divides by the number of workers.
FRAME_OVERHEAD_S = 0.12
"""Seconds a frame costs whatever its size, one worker."""
S_PER_MEGAPIXEL = 1.0
"""Seconds a frame costs per million pixels, one worker."""
PREVIEW_STARTUP_S = 1.0
"""What a one-frame preview costs on top (POV-Ray start-up and scene parsing are not shared)."""

router = APIRouter(tags=["lab"])


@router.get("/", include_in_schema=False)
def index() -> FileResponse:
    return FileResponse(INDEX_HTML, media_type="text/html", headers={"Cache-Control": "no-cache"})


@router.get("/jobs/{job_id}", include_in_schema=False)
def job_page(job_id: str) -> FileResponse:
    """The lab's job page: the same page, which reads the id from the URL."""
    return FileResponse(INDEX_HTML, media_type="text/html", headers={"Cache-Control": "no-cache"})


VENDOR = "/static/vendor"
"""Swagger UI (npm swagger-ui-dist 5.36.0) and ReDoc (npm redoc 2.5.4), vendored with their licences:
a lab network without internet still gets its API documentation."""


@router.get("/docs", include_in_schema=False)
def swagger_docs() -> HTMLResponse:
    return get_swagger_ui_html(openapi_url="/openapi.json", title="shadowgt API",
                               swagger_js_url=f"{VENDOR}/swagger-ui/swagger-ui-bundle.js",
                               swagger_css_url=f"{VENDOR}/swagger-ui/swagger-ui.css", swagger_favicon_url="data:,")


@router.get("/redoc", include_in_schema=False)
def redoc_docs() -> HTMLResponse:
    return get_redoc_html(openapi_url="/openapi.json", title="shadowgt API", redoc_js_url=f"{VENDOR}/redoc/redoc.standalone.js",
                          redoc_favicon_url="data:,", with_google_fonts=False)


@lru_cache(maxsize=1)
def _zones() -> tuple[str, ...]:
    return tuple(sorted(available_timezones()))


@router.get("/v1/timezones", response_model=list[str], tags=["sun"])
def timezones(owner: CallerDep) -> list[str]:
    """IANA time zone names accepted by ``location.timezone``, sorted."""
    return list(_zones())


@router.get("/v1/estimate-rates", response_model=EstimateRates, tags=["lab"])
def estimate_rates(queue: QueueDep, owner: CallerDep, settings: SettingsDep) -> EstimateRates:
    """The per-frame costs behind the lab form's time estimate, and how many workers there are now."""
    return EstimateRates(
        frame_overhead_s=FRAME_OVERHEAD_S,
        s_per_megapixel=S_PER_MEGAPIXEL,
        preview_startup_s=PREVIEW_STARTUP_S,
        workers=Worker.count(connection=queue.redis),
        render_processes=settings.render_processes,
    )
