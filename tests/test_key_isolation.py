"""A key sees only its own objects, on every route (issue 24, item 1): a walk over the OpenAPI document.

Key A makes one of each object for real (a rendered job with every kind of frame file, its footage
and overlays, an evaluation, a preview with a backdrop, a calibration, a fit, image and mesh assets);
then every operation that takes an id, in its path, its query or its body, is called by key B
with A's ids. B gets the documented not-found answer (404; a 422 naming the field for an asset
referred to from a body) and never A's data, while A gets its object from the same call. The
walk reads the document, so a route added tomorrow is covered: an id parameter it cannot make an
object for fails the test, naming the maker to add.
"""

from __future__ import annotations

import re

import pytest
from fastapi.testclient import TestClient

from shadowgt.settings import Settings
from tests.objects import LABEL_POLYGON, fit_body, make_objects, multipart_bodies, small_request
from tests.stack import stack_env, start_worker, stop_process
from tests.openapi_walk import operations, resolve

pytestmark = pytest.mark.timeout(600)  # the module's fixture renders, overlays, scores and previews for real

A, B = {"X-API-Key": "key-a"}, {"X-API-Key": "key-b"}

PATH_OBJECTS = {"job_id": "job", "evaluation_id": "evaluation", "preview_id": "preview",
                "calibration_id": "calibration", "fit_id": "fit", "asset_id": "image", "index": "frame",
                "footage_id": "footage"}
"""Path parameter → which of A's objects fills it (a maker below makes each)."""
ROUTE_OBJECTS = {"/v1/jobs/{job_id}/overlay.mp4": {"job_id": "footage_job"}}
"""Routes whose parameter takes another of A's objects than PATH_OBJECTS says (the video of a footage-timed job)."""
FILE_NAMES = {
    "/v1/jobs/{job_id}/frames/{index}/{name}": ["mask.png", "image.png", "shadowless.png", "attached.png",
                                                "penumbra.png", "objects.png", "shadows.png"],
    "/v1/previews/{preview_id}/{name}": ["image.png", "mask.png", "shadowless.png", "overlay.png",
                                         "backdrop-overlay.png"],
}
"""Every file a ``{name}`` route serves: A's objects have them all."""
REFERENCE = re.compile(r"POST (/v1/[a-z-]+)")
"""A body or query field whose description says where its id comes from refers to an object."""


@pytest.fixture(scope="module")
def world(redis_server, tmp_path_factory):
    """The app with keys A and B, and one of each of A's objects (made with a worker): their ids."""
    from service.app import create_app

    redis_server.client().flushall()
    tmp = tmp_path_factory.mktemp("keys")
    data = tmp / "data"
    # The body walk queues four fits of A's (no worker runs them then): room for them all.
    client = TestClient(create_app(Settings(REDIS_URL=redis_server.url, SHADOWGT_DATA_DIR=data,
                                            SHADOWGT_API_KEYS="key-a,key-b", SHADOWGT_MAX_ACTIVE_FITS_PER_KEY=8)))
    worker = start_worker(stack_env(redis_server.url, data), log=tmp / "worker.log")
    try:
        ids = make_objects(client, A)
    finally:
        stop_process(worker)
    return client, ids


@pytest.fixture(scope="module")
def doc(world) -> dict:
    client, _ = world
    return client.get("/openapi.json").json()


def urls(path: str, ids: dict) -> list[str]:
    """``path`` filled with A's ids (every file name for a ``{name}`` route); fails for an unknown parameter."""
    out = path
    for name in re.findall(r"\{([^}]+)\}", path):
        if name == "name":
            continue
        if name not in PATH_OBJECTS:
            pytest.fail(f"{path}: no maker for the path parameter {{{name}}}: add the object it names to "
                        "PATH_OBJECTS (and make one in the world fixture)")
        out = out.replace("{" + name + "}", ids[ROUTE_OBJECTS.get(path, PATH_OBJECTS)[name]])
    if "{name}" not in out:
        return [out]
    if path not in FILE_NAMES:
        pytest.fail(f"{path}: add the file names it serves to FILE_NAMES")
    return [out.replace("{name}", n) for n in FILE_NAMES[path]]


def id_query_parameters(op: dict) -> list[str]:
    return [p["name"] for p in op.get("parameters", []) if p["in"] == "query"
            and (p["name"] == "id" or p["name"].endswith("_id") or REFERENCE.search(p.get("description", "")))]


def body_references(doc: dict, schema: dict, seen=None, component=None):
    """(component, field, where its id comes from) for each field of a request body that refers to an object."""
    seen = set() if seen is None else seen
    if "$ref" in schema:
        name = schema["$ref"].rsplit("/", 1)[-1]
        if name not in seen:
            seen.add(name)
            yield from body_references(doc, doc["components"]["schemas"][name], seen, name)
        return
    for key in ("anyOf", "oneOf", "allOf"):
        for sub in schema.get(key, []):
            yield from body_references(doc, sub, seen, component)
    for sub in (schema.get("items"), schema.get("additionalProperties")):
        if isinstance(sub, dict):
            yield from body_references(doc, sub, seen, component)
    for name, prop in schema.get("properties", {}).items():
        types = {s.get("type") for s in resolve(doc, prop)}
        m = REFERENCE.search(prop.get("description", "") or "")
        if "string" in types and (m or name.endswith("_id")):
            yield component, name, m.group(1) if m else name
        yield from body_references(doc, prop, seen, component)


SOURCES = {"/v1/assets": "no such asset", "/v1/footage": "no such footage"}
"""Where a body's id comes from → the words of the 422 another key gets for it."""


def body_with_reference(path: str, component: str, field: str, ids: dict) -> dict:
    """A valid body for ``path`` whose ``component.field`` holds A's object; fails when none is known."""
    req, extra = small_request(), {}
    if (component, field) == ("FitLabel", "mask"):
        return fit_body(ids["label"])
    if (component, field) == ("FitLabel", "ignore"):
        return fit_body(ids["label"], footage_frame=0, polygons=[LABEL_POLYGON], ignore=ids["label"])
    if (component, field) == ("TimeFootage", "footage"):
        req["time"] = {"footage": ids["footage"]}
        if path == "/v1/sun":
            return {"location": req["location"], "time": req["time"]}
    elif (component, field) == ("Mesh", "asset"):
        req["scene"]["objects"].append({"type": "mesh", "asset": ids["mesh"], "position_m": [0.5, 0.5, 0], "scale": 0.2})
    elif (component, field) == ("Texture", "asset"):
        req["scene"]["ground"] = {"texture": {"asset": ids["image"], "size_m": [1.0, 1.0]}}
    elif (component, field) == ("PreviewCreate", "backdrop"):
        extra["backdrop"] = ids["image"]
    else:
        pytest.fail(f"{path}: no maker for {component}.{field} (an id in the body): add one to body_with_reference")
    if path == "/v1/jobs" and not extra:
        return req
    if path == "/v1/previews":
        return {"request": req, "frame_index": 0, **extra}
    if path == "/v1/fits" and component == "TimeFootage":
        # A label drawn, not uploaded: the only object of A's in the body is the request's footage.
        return fit_body("", request=req, footage_frame=0, polygons=[LABEL_POLYGON])
    if path == "/v1/fits" and not extra:
        # A's label for the fit; B's request names A's mesh or texture first, and is refused for it.
        return fit_body(ids["label"], request=req)
    pytest.fail(f"{path}: body_with_reference does not know how to wrap {component}.{field} for this route")


def assert_not_found(r, what) -> None:
    assert r.status_code == 404, (what, r.status_code, r.text[:300])
    assert r.headers["content-type"].startswith("application/json") and set(r.json()) == {"detail"}, (what, r.text[:300])


def leaks(text: str, ids: dict) -> list[str]:
    return [k for k, v in ids.items() if k != "frame" and v in text]


def test_another_key_gets_404_for_every_route_that_takes_an_id(world, doc):
    client, ids = world
    bodies = multipart_bodies()
    changing, reading, tried = [], [], set()
    for path, method, op in operations(doc):
        if not path.startswith("/v1/"):
            continue
        assert not id_query_parameters(op), f"{method} {path}: an id in the query: add a maker for it"
        if "{" in path:
            (reading if method == "get" else changing).append((path, method, op))
    # Changes first: B's tries must leave A's objects as they were, which the reads then show.
    for path, method, op in changing:
        kwargs = {}
        if "requestBody" in op:
            if (method, path) not in bodies:
                pytest.fail(f"{method} {path}: add its body to multipart_bodies")
            kwargs = bodies[(method, path)]
        for url in urls(path, ids):
            params = {"purge": "true"} if method == "delete" else None
            assert_not_found(client.request(method.upper(), url, headers=B, params=params, **kwargs), (method, url))
            assert 404 in {int(c) for c in op["responses"]}, (method, path, "404 is not documented")
            tried.add((method, path))
    for path, method, op in reading:
        for url in urls(path, ids):
            mine = client.get(url, headers=A)
            assert mine.status_code == 200, (url, "A cannot read its own object", mine.status_code, mine.text[:300])
            theirs = client.get(url, headers=B)
            assert_not_found(theirs, url)
            assert theirs.content != mine.content
            tried.add((method, path))
    assert client.get(f"/v1/jobs/{ids['job']}", headers=A).json()["status"] == "finished"  # B's DELETE did nothing
    assert {("get", "/v1/jobs/{job_id}/frames/{index}/footage-overlay.png"), ("post", "/v1/jobs/{job_id}/evaluate"),
            ("get", "/v1/jobs/{job_id}/evaluations/{evaluation_id}"), ("get", "/v1/assets/{asset_id}"),
            ("get", "/v1/calibrations/{calibration_id}"), ("get", "/v1/previews/{preview_id}/{name}"),
            ("delete", "/v1/jobs/{job_id}"), ("get", "/v1/footage/{footage_id}"), ("get", "/v1/footage/{footage_id}/times"),
            ("get", "/v1/footage/{footage_id}/frames/{index}.png"), ("delete", "/v1/footage/{footage_id}"),
            ("get", "/v1/jobs/{job_id}/overlay.mp4")} <= tried, tried


def test_another_key_cannot_use_an_object_from_a_body(world, doc):
    client, ids = world
    found = []
    for path, method, op in operations(doc):
        content = op.get("requestBody", {}).get("content", {})
        for kind, body in content.items():
            for component, field, source in body_references(doc, body["schema"]):
                assert source in SOURCES, f"{component}.{field} refers to {source}: add a maker for it"
                payload = body_with_reference(path, component, field, ids)
                r = client.request(method.upper(), path, json=payload, headers=B)
                assert r.status_code == 422, (path, component, field, r.status_code, r.text[:300])
                [err] = r.json()["detail"]
                assert err["loc"][0] == "body" and err["loc"][-1] == field and SOURCES[source] in err["msg"], err
                mine = client.request(method.upper(), path, json=payload, headers=A)
                assert mine.status_code in (200, 202), (path, component, field, "A cannot use its own", mine.text[:300])
                found.append((path, component, field))
    assert {("/v1/jobs", "Mesh", "asset"), ("/v1/jobs", "Texture", "asset"), ("/v1/previews", "PreviewCreate", "backdrop"),
            ("/v1/previews", "Mesh", "asset"), ("/v1/jobs", "TimeFootage", "footage"),
            ("/v1/sun", "TimeFootage", "footage"), ("/v1/previews", "TimeFootage", "footage"),
            ("/v1/fits", "FitLabel", "mask"), ("/v1/fits", "FitLabel", "ignore"),
            ("/v1/fits", "Mesh", "asset"), ("/v1/fits", "TimeFootage", "footage")} <= set(found), found


def test_another_key_sees_none_of_a_keys_ids_in_any_listing(world, doc):
    client, ids = world
    for path, method, op in operations(doc):
        if method == "get" and "{" not in path and not any(p.get("required") for p in op.get("parameters", [])):
            r = client.get(path, headers=B)
            assert r.status_code == 200, (path, r.status_code)
            assert not leaks(r.text, ids), (path, leaks(r.text, ids))
    assert ids["job"] in client.get("/v1/jobs", headers=A).text


def test_a_route_the_walk_cannot_make_an_object_for_fails_it():
    """Tomorrow's ``/v1/widgets/{widget_id}`` or a new id in a body must fail the walk, naming what to add."""
    with pytest.raises(pytest.fail.Exception, match="PATH_OBJECTS"):
        urls("/v1/widgets/{widget_id}", {})
    with pytest.raises(pytest.fail.Exception, match="FILE_NAMES"):
        urls("/v1/fits/{job_id}/{name}", {"job": "x"})
    with pytest.raises(pytest.fail.Exception, match="body_with_reference"):
        body_with_reference("/v1/fits", "FitCreate", "labels", {})
    assert id_query_parameters({"parameters": [{"in": "query", "name": "widget_id"}]}) == ["widget_id"]
