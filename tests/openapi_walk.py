"""Walking an OpenAPI document: its operations, schemas resolved, the JSON bodies and their examples
(tests/test_strict_params.py, test_openapi_answers.py, test_key_isolation.py)."""

from __future__ import annotations

SOME_ID = "0123456789abcdef0123456789abcdef"
"""An id of the right shape that names nothing."""


def resolve(doc: dict, schema: dict) -> list[dict]:
    """``schema`` with $ref followed and anyOf/oneOf/allOf spread: the alternatives a value may match."""
    if "$ref" in schema:
        name = schema["$ref"].rsplit("/", 1)[-1]
        return resolve(doc, doc["components"]["schemas"][name])
    for key in ("anyOf", "oneOf", "allOf"):
        if key in schema:
            return [s for sub in schema[key] for s in resolve(doc, sub)]
    return [schema]


def scalar_type(doc: dict, schema: dict) -> str | None:
    """integer, number or boolean when every non-null alternative is that type; else None."""
    types = {s.get("type") for s in resolve(doc, schema)} - {"null"}
    if types == {"integer"}:
        return "integer"
    if types in ({"number"}, {"number", "integer"}):
        return "number"
    if types == {"boolean"}:
        return "boolean"
    return None


def operations(doc: dict):
    """(path, method, operation) for every operation of the document."""
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            yield path, method, op


def json_bodies(doc: dict) -> list[tuple[str, str, str, list[dict]]]:
    """(path, method, schema name, documented examples) of every JSON request body."""
    out = []
    for path, method, op in operations(doc):
        body = op.get("requestBody", {}).get("content", {}).get("application/json")
        if body:
            name = body["schema"]["$ref"].rsplit("/", 1)[-1]
            out.append((path, method, name, doc["components"]["schemas"][name].get("examples", [])))
    return out
