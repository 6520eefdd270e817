"""JSON request bodies, parsed and validated off the event loop.

FastAPI validates a pydantic body parameter on the event loop, before a sync
route's threadpool: an 8 MiB scene with thousands of prisms would stall every
other request (``/healthz`` included) while it runs. The routes here take
their model from :func:`json_body` instead, a dependency that reads the raw
bytes and runs ``json.loads`` and ``model_validate`` in the threadpool;
:func:`body_schema` keeps the OpenAPI schema documenting the model as the
request body, and :func:`add_body_schemas` puts the models' schemas among the
document's components.

Errors keep FastAPI's 422 shape (``loc`` starts with ``"body"``); a body that
is not UTF-8 is a 400, as FastAPI answers it.
"""

from __future__ import annotations

from typing import Annotated, Any, TypeVar

from fastapi import Depends, HTTPException, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, ValidationError
from pydantic.json_schema import models_json_schema

from service.auth import CallerDep
from service.schemas import FitCreate, PreviewCreate, SunRequest
from shadowgt.request import JobRequest

M = TypeVar("M", bound=BaseModel)

REF_TEMPLATE = "#/components/schemas/{model}"


def parse_body(model: type[M], body: bytes) -> M:
    """``body`` (JSON bytes) as ``model``; raises RequestValidationError (422) or HTTPException (400).

    pydantic-core parses the JSON itself (``model_validate_json``): no Python objects for the
    raw document, and the GIL is free again at each Python validator (each object), where
    ``json.loads`` held it for the whole 8 MiB (3.5 s on a loaded machine). It names the field
    of a NaN, Infinity or 1e309, and refuses nesting too deep and integers too long as
    ``json_invalid``.
    """
    try:
        body.decode("utf-8")
    except UnicodeDecodeError:
        raise HTTPException(status_code=400, detail="the body is not UTF-8 JSON") from None
    try:
        return model.model_validate_json(body)
    except ValidationError as e:
        raise RequestValidationError([{**err, "loc": ("body", *err["loc"])} for err in e.errors()]) from None


def json_body(model: type[M]):
    """A dependency giving the request body validated as ``model``, parsed in the threadpool."""

    async def dependency(request: Request, owner: CallerDep) -> M:
        # The key is checked first (a 401 before any 422); BodyGuard checked it before reading.
        body = await request.body()
        return await run_in_threadpool(parse_body, model, body)

    dependency.__name__ = f"{model.__name__}_body"
    return Depends(dependency)


JobBody = Annotated[JobRequest, json_body(JobRequest)]
PreviewBody = Annotated[PreviewCreate, json_body(PreviewCreate)]
SunBody = Annotated[SunRequest, json_body(SunRequest)]
BODY_MODELS = [JobRequest, PreviewCreate, SunRequest, FitCreate]
"""The JSON bodies the routes take: their schemas go into the OpenAPI components."""


def body_schema(model: type[BaseModel], description: str | None = None) -> dict[str, Any]:
    """``openapi_extra`` for a route whose body is ``model`` (its schema is a component, see add_body_schemas)."""
    body: dict[str, Any] = {"required": True,
                            "content": {"application/json": {"schema": {"$ref": REF_TEMPLATE.format(model=model.__name__)}}}}
    if description:
        body["description"] = description
    return {"requestBody": body}


def add_body_schemas(openapi: dict, models: list[type[BaseModel]]) -> dict:
    """Add the JSON schemas of ``models`` (and the models they use) to ``openapi``'s components."""
    _, top = models_json_schema([(m, "validation") for m in models], ref_template=REF_TEMPLATE)
    schemas = openapi.setdefault("components", {}).setdefault("schemas", {})
    for name, schema in top.get("$defs", {}).items():
        schemas.setdefault(name, schema)
    return openapi
