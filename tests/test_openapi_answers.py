"""The answers agree with the OpenAPI document (issue 26, item 8): every operation, walked from the
document, documents the status codes it gives when the caller has no key, when Redis is down and
when the body is too big; and a PNG bomb answers the 413 the document promises for a size limit.
"""

from __future__ import annotations

import re
import struct
import zlib

import pytest
from fastapi.testclient import TestClient

from shadowgt.settings import Settings
from tests.stack import free_port
from tests.openapi_walk import SOME_ID, json_bodies, operations, resolve

FILE_PARTS = {"files": 3, "file": 1, "frames": 1, "predictions": 1}
"""How many files each multipart field gets."""
PATH_VALUES = {"{name}": "mask.png", "{index}": "0"}


def app_client(tmp_path, **settings) -> TestClient:
    from service.app import create_app

    return TestClient(create_app(Settings(SHADOWGT_DATA_DIR=tmp_path / "data", **settings)))


def documented(doc: dict, path: str, method: str) -> set[int]:
    return {int(c) for c in doc["paths"][path][method]["responses"]}


def send(client, doc, path: str, method: str, headers=None, body: bytes | None = None):
    """One request to the operation, with what its body needs (the documented example, or form parts)."""
    op = doc["paths"][path][method]
    content = op.get("requestBody", {}).get("content", {})
    url = re.sub(r"\{[^}]+\}", lambda m: PATH_VALUES.get(m.group(0), SOME_ID), path)
    kwargs = {"headers": headers or {}}
    if body is not None:
        kwargs["content"] = body
        kwargs["headers"] = {**kwargs["headers"], "content-type": "application/octet-stream"}
    elif "application/json" in content:
        [schema] = resolve(doc, content["application/json"]["schema"])
        kwargs["json"] = schema["examples"][0]
    elif "multipart/form-data" in content:
        [schema] = resolve(doc, content["multipart/form-data"]["schema"])
        kwargs["files"] = [(name, (f"{k}.png", b"\x89PNG not really")) for name in schema["properties"]
                           for k in range(FILE_PARTS.get(name, 0))]
        kwargs["data"] = {"pattern_cols": "7", "pattern_rows": "5", "square_size_m": "0.03"} if path == "/v1/calibrations" else {}
    return client.request(method.upper(), url, **kwargs)


@pytest.fixture(scope="module")
def doc(redis_server, tmp_path_factory) -> dict:
    return app_client(tmp_path_factory.mktemp("doc"), REDIS_URL=redis_server.url).get("/openapi.json").json()


def v1_operations(doc):
    return [(p, m) for p, m, _ in operations(doc) if p.startswith("/v1/")]


def test_without_a_key_every_v1_operation_answers_401_as_documented(redis_server, tmp_path, doc):
    c = app_client(tmp_path, REDIS_URL=redis_server.url, SHADOWGT_API_KEYS="key-a")
    ops = v1_operations(doc)
    assert len(ops) >= 20, ops
    for path, method in ops:
        r = send(c, doc, path, method)
        assert r.status_code == 401, (method, path, r.status_code, r.text[:200])
        assert 401 in documented(doc, path, method), (method, path, "answers 401 but does not document it")


def test_with_redis_down_every_answer_is_documented_and_no_5xx_but_503(tmp_path, doc):
    c = app_client(tmp_path, REDIS_URL=f"redis://127.0.0.1:{free_port()}/0")
    seen = set()
    for path, method in v1_operations(doc) + [("/healthz", "get")]:
        r = send(c, doc, path, method)
        seen.add(r.status_code)
        assert r.status_code < 500 or r.status_code == 503, (method, path, r.status_code, r.text[:300])
        assert r.status_code in documented(doc, path, method), (method, path, r.status_code, "not documented")
    assert 503 in seen


def test_a_body_over_its_limit_is_413_as_documented(redis_server, tmp_path, doc):
    c = app_client(tmp_path, REDIS_URL=redis_server.url, SHADOWGT_MAX_BODY_BYTES=4096, SHADOWGT_MAX_ASSET_BYTES=4096,
                   SHADOWGT_MAX_FOOTAGE_BYTES=4096)
    with_body = [(p, m) for p, m, op in operations(doc) if "requestBody" in op]
    assert len(with_body) >= 8 and {p for p, *_ in json_bodies(doc)} <= {p for p, _ in with_body}
    for path, method in with_body:
        r = send(c, doc, path, method, body=b"x" * 200_000)
        assert r.status_code == 413, (method, path, r.status_code)
        assert 413 in documented(doc, path, method), (method, path, "answers 413 but does not document it")


def png_header_only(width: int, height: int) -> bytes:
    """A PNG that declares ``width`` × ``height`` pixels and holds next to none: a decompression bomb's header."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 1000)) + chunk(b"IEND", b"")


@pytest.mark.parametrize("side_px", [50_000, 12_000])
def test_a_png_bomb_is_413_as_documented(redis_server, tmp_path, doc, side_px):
    """50000² is over Pillow's own bound (it raises before our check); 12000² over ours alone."""
    c = app_client(tmp_path, REDIS_URL=redis_server.url)
    r = c.post("/v1/assets", files={"file": ("bomb.png", png_header_only(side_px, side_px))})
    assert r.status_code == 413, r.text
    d = r.json()["detail"][0]
    assert d["loc"] == ["body", "file"] and "pixels" in d["msg"], d
    assert "413" in doc["paths"]["/v1/assets"]["post"]["responses"]
    assert "pixel limit" in doc["paths"]["/v1/assets"]["post"]["responses"]["413"]["description"]
