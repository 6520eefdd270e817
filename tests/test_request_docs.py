"""The request models' docstrings are the generated request reference: every field is in it,
and the JSON schema (OpenAPI, the lab form's hints) keeps only each docstring's opening."""

from __future__ import annotations

import inspect
import re

import pytest
from pydantic import BaseModel

import shadowgt.request as request
from shadowgt.request.base import schema_description

MODELS = [getattr(request, n) for n in request.__all__
          if isinstance(getattr(request, n), type) and issubclass(getattr(request, n), BaseModel)]
SECTION = re.compile(r"^([A-Z][A-Za-z ]*)\n-{3,}$", re.M)


def documented_attributes(model: type) -> list[str]:
    """The names an ``Attributes`` numpydoc section lists (``a, b : type`` gives both)."""
    doc = inspect.cleandoc(model.__doc__ or "")
    heads = list(SECTION.finditer(doc))
    for k, h in enumerate(heads):
        if h.group(1) == "Attributes":
            body = doc[h.end(): heads[k + 1].start() if k + 1 < len(heads) else len(doc)]
            names = []
            for line in body.splitlines():
                if line and not line[0].isspace():
                    names += [n.strip() for n in line.split(" : ")[0].split(",")]
            return names
    return []


def test_every_model_is_found():
    assert {m.__name__ for m in MODELS} >= {"JobRequest", "Location", "TimeRange", "Camera", "Scene", "Output",
                                            "Ground", "Heightfield", "Lighting", "Texture", "Buildings", "Mesh"}


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.__name__)
def test_every_field_is_documented(model):
    documented = documented_attributes(model)
    assert sorted(documented) == sorted(model.model_fields), (
        f"{model.__name__}'s Attributes section must list each field once: "
        f"missing {sorted(set(model.model_fields) - set(documented))}, "
        f"not fields {sorted(set(documented) - set(model.model_fields))}")


def test_the_schema_keeps_the_docstrings_opening_only():
    defs = request.JobRequest.model_json_schema()["$defs"]
    for model in MODELS:
        if model is request.JobRequest:
            continue
        got = defs[model.__name__].get("description")
        assert got == schema_description(model), model.__name__
        assert got is None or not SECTION.search(got), model.__name__
    assert "Sphere" in defs and "description" not in defs["Sphere"]  # _schema_summary = False
    assert defs["Location"]["description"] == "Where the scene stands on Earth."
