"""Answers every route can give, documented on every route that can give them.

Some answers do not come from a route's own code: the API key check (401), the body guard
(service/auth.py: 400, 408, 413, 429 and 503 before the body is read), Redis or the data
directory being unavailable (503, service/errors.py). :func:`document_common_answers` adds
them to each operation of the OpenAPI document that can give them, found from what the route
depends on, so the document and the answers agree (tests/test_openapi_answers.py walks both).
A route's own description of a status code is kept.
"""

from __future__ import annotations

import fastapi.routing

from service.auth import caller
from service.deps import get_data_dir, get_queue

KEY = {401: "an API key is required (when the service has keys): X-API-Key or Authorization: Bearer"}
BODY = {
    400: "the body could not be read (not UTF-8 JSON, or a Content-Length that is not a number)",
    408: "the body did not arrive within body_timeout_s (a footage upload: then at 256 KiB/s on average)",
    413: "the body is over its limit (max_body_bytes; max_asset_bytes for POST /v1/assets, max_footage_bytes for "
         "POST /v1/footage)",
    429: "this key has max_uploads_per_key requests with a body in flight",
    503: "the API is reading max_concurrent_uploads bodies; retry after Retry-After",
}
REDIS = {503: "Redis (the job store) is unreachable; the reason is in the body"}
DATA_DIR = {503: "the data directory is unavailable; the reason is in the body"}


def _calls(dependant):
    yield dependant.call
    for sub in dependant.dependencies:
        yield from _calls(sub)


def api_routes(routes):
    """Every route of an app, with the path it has there (FastAPI 0.16x keeps included routers
    nested in ``app.routes``; older versions copy their routes, prefixed, into it)."""
    iterate = getattr(fastapi.routing, "iter_route_contexts", None)
    return list(iterate(routes)) if iterate is not None else list(routes)


def common_answers(route, has_body: bool) -> dict[int, str]:
    """Status code → description of the answers ``route`` can give whatever its own code says."""
    calls = set(_calls(route.dependant))
    out: dict[int, str] = {}
    for applies, answers in ((caller in calls, KEY), (has_body, BODY), (get_queue in calls, REDIS),
                             (get_data_dir in calls, DATA_DIR)):
        if applies:
            for code, text in answers.items():
                out[code] = f"{out[code]}; or {text}" if code in out else text
    return out


def document_common_answers(doc: dict, routes) -> dict:
    """Add :func:`common_answers` to each operation of ``doc`` (an OpenAPI document) that lacks them."""
    for route in api_routes(routes):
        if getattr(route, "dependant", None) is None or not getattr(route, "include_in_schema", False):
            continue
        ops = doc.get("paths", {}).get(route.path_format, {})
        for method in route.methods or ():
            op = ops.get(method.lower())
            if op is None:
                continue
            responses = op.setdefault("responses", {})
            for code, text in common_answers(route, "requestBody" in op).items():
                responses.setdefault(str(code), {"description": text})
    return doc


_JOB = {"job_id": "$response.body#/id"}
LINKS = {
    ("post", "/v1/jobs", "202"): {
        "GetJob": ("get", "/v1/jobs/{job_id}", _JOB),
        "ListFrames": ("get", "/v1/jobs/{job_id}/frames", _JOB),
        "GetFrameFile": ("get", "/v1/jobs/{job_id}/frames/{index}/{name}", _JOB),
        "GetArchive": ("get", "/v1/jobs/{job_id}/archive.zip", _JOB),
        "UploadFootage": ("post", "/v1/jobs/{job_id}/footage", _JOB),
        "GetFootage": ("get", "/v1/jobs/{job_id}/footage", _JOB),
        "GetFootageOverlay": ("get", "/v1/jobs/{job_id}/frames/{index}/footage-overlay.png", _JOB),
        "GetObjects": ("get", "/v1/jobs/{job_id}/objects.png", _JOB),
        "Evaluate": ("post", "/v1/jobs/{job_id}/evaluate", _JOB),
        "GetOverlayVideo": ("get", "/v1/jobs/{job_id}/overlay.mp4", _JOB),
        "CancelJob": ("delete", "/v1/jobs/{job_id}", _JOB),
    },
    ("post", "/v1/footage", "201"): {
        "GetFootageInput": ("get", "/v1/footage/{footage_id}", {"footage_id": "$response.body#/id"}),
        "GetFootageTimes": ("get", "/v1/footage/{footage_id}/times", {"footage_id": "$response.body#/id"}),
        "GetFootageFrame": ("get", "/v1/footage/{footage_id}/frames/{index}.png", {"footage_id": "$response.body#/id"}),
    },
    ("post", "/v1/jobs/{job_id}/footage", "202"): {
        "GetFootage": ("get", "/v1/jobs/{job_id}/footage", {"job_id": "$response.body#/job_id"}),
        "GetFootageOverlay": ("get", "/v1/jobs/{job_id}/frames/{index}/footage-overlay.png",
                              {"job_id": "$response.body#/job_id"}),
        "GetObjects": ("get", "/v1/jobs/{job_id}/objects.png", {"job_id": "$response.body#/job_id"}),
    },
    ("post", "/v1/jobs/{job_id}/evaluate", "202"): {
        "GetEvaluation": ("get", "/v1/jobs/{job_id}/evaluations/{evaluation_id}",
                          {"job_id": "$request.path.job_id", "evaluation_id": "$response.body#/id"}),
    },
    ("post", "/v1/previews", "202"): {
        "GetPreview": ("get", "/v1/previews/{preview_id}", {"preview_id": "$response.body#/id"}),
        "GetPreviewFile": ("get", "/v1/previews/{preview_id}/{name}", {"preview_id": "$response.body#/id"}),
    },
    ("post", "/v1/assets", "201"): {"GetAsset": ("get", "/v1/assets/{asset_id}", {"asset_id": "$response.body#/id"})},
    ("post", "/v1/assets", "200"): {"GetAsset": ("get", "/v1/assets/{asset_id}", {"asset_id": "$response.body#/id"})},
    ("post", "/v1/fits", "202"): {
        "GetFit": ("get", "/v1/fits/{fit_id}", {"fit_id": "$response.body#/id"}),
        "GetFitPlot": ("get", "/v1/fits/{fit_id}/plot.png", {"fit_id": "$response.body#/id"}),
        "CancelFit": ("delete", "/v1/fits/{fit_id}", {"fit_id": "$response.body#/id"}),
    },
    ("post", "/v1/calibrations", "202"): {
        "GetCalibration": ("get", "/v1/calibrations/{calibration_id}", {"calibration_id": "$response.body#/id"}),
    },
}
"""OpenAPI links: where the id an answer carries can be used next (clients, and schemathesis's
stateful runs, follow them from a new job to its frames, footage, overlays and evaluations)."""


def add_links(doc: dict, links: dict = LINKS) -> dict:
    """Put :data:`LINKS` into ``doc``'s responses, naming each target by its operationId."""
    paths = doc.get("paths", {})
    for (method, path, status), named in links.items():
        response = paths[path][method]["responses"][status]
        response["links"] = {name: {"operationId": paths[target][verb]["operationId"], "parameters": dict(params)}
                             for name, (verb, target, params) in named.items()}
    return doc
