"""One strict rule for bodies, query, path and form parameters, on every route (issue 26, item 8).

The walks below read the OpenAPI document, so a new route or field is covered the day it is
added: every path, query and form parameter typed integer, number or boolean, and every such
field of each JSON body's documented examples, is tried with the lax spellings pydantic would
read (``"640"`` for a number, ``640.0`` for an integer, ``4_5``, ``1.0`` for a frame index,
``yes``/``on``/``1`` for a boolean). Each must be a 422 naming that parameter in the contract's
terms, where the canonical spelling is not.
"""

from __future__ import annotations

import copy
import re

import pytest
from fastapi.testclient import TestClient

from shadowgt.settings import Settings
from tests.openapi_walk import SOME_ID, json_bodies, operations, resolve, scalar_type

PATH_TEXT = {"name": "mask.png"}
"""Text path parameters that are not ids: a value the route knows."""

LAX_TEXT = {
    "integer": ["1.0", "1e0", "+1", "01", "1_0", " 1", "0x1", "true"],
    "number": ["4_5", " 45", "45 ", "+45", ".5", "5.", "045", "0x10", "NaN", "Infinity", "-inf", "1e999", "true"],
    "boolean": ["yes", "on", "1", "0", "off", "no", "True", "FALSE", "t"],
}
"""Lax spellings of a query, path or form value of each type (pydantic reads most of them)."""

CANONICAL_TEXT = {"boolean": "true"}


@pytest.fixture(scope="module")
def client(redis_server, tmp_path_factory):
    from service.app import create_app

    redis_server.client().flushall()
    app = create_app(Settings(REDIS_URL=redis_server.url, SHADOWGT_DATA_DIR=tmp_path_factory.mktemp("data"),
                              SHADOWGT_MAX_ACTIVE_JOBS_PER_KEY=1000, SHADOWGT_MAX_ACTIVE_PREVIEWS_PER_KEY=1000))
    return TestClient(app)


@pytest.fixture(scope="module")
def doc(client) -> dict:
    return client.get("/openapi.json").json()


def typed_parameters(doc: dict) -> list[tuple[str, str, str, str]]:
    """(path, method, parameter name, type) for every path and query parameter of a typed kind."""
    out = []
    for path, method, op in operations(doc):
        for p in op.get("parameters", []):
            kind = scalar_type(doc, p["schema"])
            if p["in"] in ("path", "query") and kind:
                out.append((path, method, p["name"], kind))
    return out


def valid_text(doc: dict, param: dict) -> str:
    kind = scalar_type(doc, param["schema"])
    if kind:
        s = next(s for s in resolve(doc, param["schema"]) if s.get("type") != "null")
        # The least allowed value (an exclusive minimum is not itself allowed: one above it).
        low = s["minimum"] if "minimum" in s else s["exclusiveMinimum"] + 1 if "exclusiveMinimum" in s else 0
        return CANONICAL_TEXT["boolean"] if kind == "boolean" else str(int(low) if kind == "integer" else low)
    if param["in"] == "path":
        return PATH_TEXT.get(param["name"], SOME_ID)
    enum = next((s["enum"] for s in resolve(doc, param["schema"]) if "enum" in s), None)
    return str(param["schema"].get("default") or (enum[0] if enum else "x"))


def call(client, doc, path: str, method: str, values: dict[str, str]):
    op = doc["paths"][path][method]
    url = path
    query = {}
    for p in op.get("parameters", []):
        text = values.get(p["name"], valid_text(doc, p))
        if p["in"] == "path":
            url = url.replace("{" + p["name"] + "}", text)
        elif p["in"] == "query" and (p.get("required") or p["name"] in values):
            query[p["name"]] = text
    return client.request(method.upper(), url, params=query)


STRICT_WORDS = re.compile(r"as JSON writes one|true or false")
"""What the strict rule's refusals say (service/params.py)."""


def assert_names(r, loc: list, *, ours: bool = True) -> None:
    assert r.status_code == 422, (loc, r.status_code, r.text[:300])
    errors = r.json()["detail"]
    assert [e["loc"] for e in errors] == [loc], (loc, errors)
    msg = errors[0]["msg"]
    assert not re.search(r"Value error|pydantic|function-|\[type=", msg), msg
    if ours:
        assert STRICT_WORDS.search(msg), msg


def test_the_walk_finds_the_parameters_the_issue_names(doc):
    found = {(path, name) for path, _, name, _ in typed_parameters(doc)}
    assert {("/v1/timezone", "latitude_deg"), ("/v1/jobs/{job_id}/frames/{index}/{name}", "index"),
            ("/v1/jobs/{job_id}", "purge"), ("/v1/jobs/{job_id}/frames", "offset")} <= found, found


def test_every_typed_path_and_query_parameter_takes_only_its_json_text(client, doc):
    params = typed_parameters(doc)
    assert len(params) >= 8, params
    for path, method, name, kind in params:
        where = next(p["in"] for p in doc["paths"][path][method]["parameters"] if p["name"] == name)
        param = next(p for p in doc["paths"][path][method]["parameters"] if p["name"] == name)
        r = call(client, doc, path, method, {name: valid_text(doc, param)})
        assert not (r.status_code == 422 and [where, name] in [e["loc"] for e in r.json()["detail"]]), (path, name, r.text)
        for lax in LAX_TEXT[kind]:
            assert_names(call(client, doc, path, method, {name: lax}), [where, name])


def form_fields(doc: dict) -> list[tuple[str, str, dict, str, str]]:
    """(path, method, form schema, field, type) for every typed field of a multipart body."""
    out = []
    for path, method, op in operations(doc):
        body = op.get("requestBody", {}).get("content", {}).get("multipart/form-data")
        if body:
            [schema] = resolve(doc, body["schema"])
            for name, prop in schema["properties"].items():
                if kind := scalar_type(doc, prop):
                    out.append((path, method, schema, name, kind))
    return out


def canonical_text(doc: dict, prop: dict) -> str:
    """A form field's least allowed value as its JSON text (1 where the schema gives no bound)."""
    kind = scalar_type(doc, prop)
    if kind == "boolean":
        return CANONICAL_TEXT[kind]
    s = next(s for s in resolve(doc, prop) if s.get("type") != "null")
    low = s["minimum"] if "minimum" in s else s["exclusiveMinimum"] + 1 if "exclusiveMinimum" in s else 1
    return str(int(low) if kind == "integer" else low)


def post_form(client, doc, path: str, method: str, schema: dict, values: dict[str, str]):
    """The form with ``values``, its other required typed fields canonical and in range (optional ones
    left out: some exclude each other, as a video's ``speedup`` and stills' ``interval_s``), and a
    stand-in file for each required file."""
    data, files = {}, []
    required = set(schema.get("required", []))
    for name, prop in schema["properties"].items():
        kind = scalar_type(doc, prop)
        if name in values:
            data[name] = values[name]
        elif kind and name not in required:
            continue
        elif kind == "boolean":
            data[name] = CANONICAL_TEXT[kind]
        elif kind:
            low = next(s for s in resolve(doc, prop) if s.get("type") != "null").get("minimum", 1)
            data[name] = str(int(low) if kind == "integer" else low)
        elif name in schema.get("required", []):
            files.append((name, ("x.bin", b"not a file of any kind")))
    url = re.sub(r"\{[^}]+\}", SOME_ID, path)
    return client.request(method.upper(), url, data=data, files=files or None)


def test_every_typed_form_field_takes_only_its_json_text(client, doc):
    fields = form_fields(doc)
    assert {(p, n) for p, _, _, n, _ in fields} >= {("/v1/calibrations", "pattern_cols"),
                                                    ("/v1/calibrations", "square_size_m"),
                                                    ("/v1/jobs/{job_id}/evaluate", "ignore_penumbra")}, fields
    for path, method, schema, name, kind in fields:
        r = post_form(client, doc, path, method, schema, {name: canonical_text(doc, schema["properties"][name])})
        # Its canonical text passes the strict rule (the route may still refuse the stand-in file, or a
        # field that needs another: stills' interval_s with what is not a zip of stills).
        assert not (r.status_code == 422 and any(e["loc"] == ["body", name] and STRICT_WORDS.search(e["msg"])
                                                 for e in r.json()["detail"])), r.text
        for lax in LAX_TEXT[kind]:
            assert_names(post_form(client, doc, path, method, schema, {name: lax}), ["body", name])


# --- JSON bodies ---------------------------------------------------------------------------


def child_schemas(doc: dict, schemas: list[dict], key) -> list[dict]:
    out = []
    for s in schemas:
        for alt in resolve(doc, s):
            if isinstance(key, int):
                items = alt.get("prefixItems", [])
                if key < len(items):
                    out.append(items[key])
                elif isinstance(alt.get("items"), dict):
                    out.append(alt["items"])
            elif key in alt.get("properties", {}):
                out.append(alt["properties"][key])
    return out


def leaves(value, path=()):
    """(path, value) for every number and boolean in a JSON document."""
    if isinstance(value, dict):
        for k, v in value.items():
            yield from leaves(v, (*path, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from leaves(v, (*path, i))
    elif isinstance(value, (bool, int, float)):
        yield path, value


def lax_json(kind: str, value) -> list:
    """Lax stand-ins for a JSON value of ``kind``: text for numbers, floats for integers, 1 and text for booleans."""
    if kind == "integer":
        return [float(value), str(value), True]
    if kind == "number":
        return [str(value), True]
    return [str(value).lower(), int(value), "yes"]


def contract_loc(loc: list, body) -> list:
    """``loc`` without the tags of tagged unions (``scene.objects.0.cylinder.radius_m`` names the
    object's ``type`` too, as every error of this API does): the path into the body."""
    out, node = [], body
    for part in loc:
        if isinstance(node, dict) and part == node.get("type") and part not in node:
            continue  # the discriminator's value, not a field
        out.append(part)
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            node = None
    return out


def set_at(doc_value, path, value):
    node = doc_value
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value


def test_every_typed_field_of_every_json_body_takes_only_json_numbers_and_booleans(client, doc):
    bodies = json_bodies(doc)
    assert {p for p, *_ in bodies} >= {"/v1/jobs", "/v1/previews", "/v1/sun", "/v1/camera-poses"}, bodies
    tried = 0
    for path, method, name, examples in bodies:
        assert examples, f"{name} ({method.upper()} {path}) has no example: add one (the walk starts from it)"
        root = [{"$ref": f"#/components/schemas/{name}"}]
        for example in examples:
            r = client.request(method.upper(), path, json=example)
            assert r.status_code < 300, (path, "the documented example is refused", r.text[:500])
            for where, value in leaves(example):
                schemas = root
                for key in where:
                    schemas = child_schemas(doc, schemas, key)
                kinds = {scalar_type(doc, s) for s in schemas}
                if len(kinds) != 1 or None in kinds:
                    continue
                kind = kinds.pop()
                for lax in lax_json(kind, value):
                    body = copy.deepcopy(example)
                    set_at(body, where, lax)
                    r = client.request(method.upper(), path, json=body)
                    assert r.status_code == 422, (path, where, lax, r.status_code)
                    locs = [["body", *contract_loc(e["loc"][1:], body)] for e in r.json()["detail"]]
                    full = ["body", *where]
                    # A boolean in a vector is named at the vector (shadowgt.request._Strict looks one level deep).
                    named = [full] + ([full[:-1]] if isinstance(full[-1], int) and lax is True else [])
                    assert len(locs) == 1 and locs[0] in named, (path, where, lax, r.json()["detail"])
                    assert not re.search(r"Value error|pydantic|function-", r.json()["detail"][0]["msg"])
                    tried += 1
    assert tried > 100, tried


def test_the_issues_examples(client):
    """The four instances issue 26 names, as the lax rule read them."""
    r = client.get("/v1/timezone", params={"latitude_deg": "4_5", "longitude_deg": "0"})
    assert_names(r, ["query", "latitude_deg"])
    assert client.get("/v1/timezone", params={"latitude_deg": "45", "longitude_deg": "0"}).status_code == 200
    assert_names(client.get(f"/v1/jobs/{SOME_ID}/frames/1.0/mask.png"), ["path", "index"])
    for text in ("yes", "on", "1"):
        assert_names(client.delete(f"/v1/jobs/{SOME_ID}", params={"purge": text}), ["query", "purge"])
    from service.schemas import PoseRequest

    pose = PoseRequest.model_config["json_schema_extra"]["examples"][0]
    assert client.post("/v1/camera-poses", json=pose).status_code == 200
    assert_names(client.post("/v1/camera-poses", json={**pose, "width_px": 640.0}), ["body", "width_px"], ours=False)
    bad = copy.deepcopy(pose)
    bad["points"][0]["image_px"][0] = "151.2"
    assert_names(client.post("/v1/camera-poses", json=bad), ["body", "points", 0, "image_px", 0], ours=False)


def test_a_caller_without_a_key_gets_401_before_a_word_about_its_parameters(redis_server, tmp_path):
    from service.app import create_app

    c = TestClient(create_app(Settings(REDIS_URL=redis_server.url, SHADOWGT_DATA_DIR=tmp_path, SHADOWGT_API_KEYS="key-a")))
    for url in ("/v1/timezone?latitude_deg=4_5&longitude_deg=0", f"/v1/jobs/{SOME_ID}/frames/1.0/mask.png"):
        assert c.get(url).status_code == 401, url
        assert_names(c.get(url, headers={"X-API-Key": "key-a"}), ["query", "latitude_deg"] if "timezone" in url
                     else ["path", "index"])
    assert c.delete(f"/v1/jobs/{SOME_ID}?purge=yes").status_code == 401
