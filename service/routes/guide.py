"""The guide (the MkDocs site built from ``docs/``) at ``/guide/``, so a lab without internet can read it.

Public, like ``/docs``. The built site is looked for, in order, at
``SHADOWGT_GUIDE_DIR``, at ``site/`` in the checkout this code runs from
(``mkdocs build``, which ``scripts/install.sh`` runs), and at
``<prefix>/share/shadowgt/guide`` of the Python environment (where the
container image builds it). Files are served by Starlette's ``StaticFiles``
(``html=True``: ``lab/`` is ``lab/index.html``), which refuses paths that leave
the folder; the API builds nothing.
"""

from __future__ import annotations

import os
import sys
from functools import lru_cache
from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles

CHECKOUT_SITE = Path(__file__).resolve().parent.parent.parent / "site"
"""``mkdocs build``'s output in a checkout (``mkdocs.yml``'s ``site_dir``)."""
INSTALLED_SITE = Path(sys.prefix) / "share" / "shadowgt" / "guide"
"""Where an installed package's guide lives (the Dockerfile builds it there)."""

router = APIRouter(tags=["guide"])


def guide_dir(configured: Path | None) -> Path | None:
    """The built site to serve: ``configured`` (``SHADOWGT_GUIDE_DIR``) when given, else the first built one."""
    candidates = [Path(configured)] if configured else [CHECKOUT_SITE, INSTALLED_SITE]
    return next((c for c in candidates if (c / "index.html").is_file()), None)


@lru_cache(maxsize=4)
def _files(site: Path) -> StaticFiles:
    return StaticFiles(directory=site, html=True)


def _not_built(configured: Path | None) -> JSONResponse:
    where = (f"SHADOWGT_GUIDE_DIR ({configured}) holds no built site" if configured else
             f"no built site at {CHECKOUT_SITE} or {INSTALLED_SITE}")
    return JSONResponse({"detail": f"the guide is not built: {where}. Build it with `mkdocs build` in the "
                                   "checkout (scripts/install.sh does), or set SHADOWGT_GUIDE_DIR to a built site."},
                        status_code=404)


@router.get("/guide", include_in_schema=False)
def guide_root() -> RedirectResponse:
    return RedirectResponse("/guide/", status_code=307)


@router.api_route("/guide/{path:path}", methods=["GET", "HEAD"], include_in_schema=False)
async def guide(path: str, request: Request) -> Response:
    configured = request.app.state.settings.guide_dir
    site = guide_dir(configured)
    if site is None:
        return _not_built(configured)
    # As StaticFiles does for a mount: '.' and '..' resolved, then lookup_path refuses what leaves the folder.
    relative = os.path.normpath(os.path.join(*path.split("/"))) if path else "."
    return await _files(site).get_response(relative, request.scope)
