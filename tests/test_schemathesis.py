"""Property-based tests from the OpenAPI schema: no 5xx, every response documented.

Two runs, both bounded: every operation on its own (schemathesis' examples, with path parameters
drawn from real objects too: a rendered job with footage, overlays and an evaluation, a preview
with its files, a calibration, assets, made with a worker first, so the fuzzer reaches their
files and results), and a stateful run that follows the document's links from what a POST
answers (a new job's id into its frames, footage, overlays and evaluations; a preview's into its
files; an asset's, a calibration's).
"""

from __future__ import annotations

import copy
import shutil

import pytest
import schemathesis
import schemathesis.specs.openapi.checks as oc
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from schemathesis.generation.meta import TestPhase

from shadowgt.settings import Settings
from tests.objects import H, W, make_objects, multipart_bodies, png, small_request, small_video
from tests.stack import stack_env, start_worker, stop_process

pytestmark = pytest.mark.timeout(900)  # the per-operation run alone takes ~3 min on two busy cores

# The schema cannot say everything the request model checks (IANA zones, cross-field rules),
# so a schema-valid request may rightly get a 422 naming its field: positive-data acceptance
# is not asserted. Everything else is: no 5xx, documented status codes, content types,
# response bodies and headers.
EXCLUDED = [oc.positive_data_acceptance]
REQUEST_TIMEOUT_S = 60
"""Schemathesis' 10 s default: a footage frame's decode (a bounded process started for it) took
longer under a load of 20 on two cores, and a timed-out call is flaky, not a finding. A hang still
fails, at this bound."""
EXCLUDED_STATEFUL = [*EXCLUDED, oc.negative_data_rejection]
"""The stateful run puts a valid body in place of some generated ones (valid_bodies), which a case
generated as negative elsewhere (a header, the query) would count as accepted negative data;
negative data is the per-operation run's to check."""

FILE_NAMES = ["mask.png", "image.png", "shadowless.png", "attached.png", "penumbra.png", "objects.png", "shadows.png",
              "overlay.png", "backdrop-overlay.png", "footage.jpg", "footage-overlay.png"]


def seeded_path_parameters(ids: dict[str, str]) -> dict[str, list]:
    """Path parameter → real values to draw from beside the generated one."""
    return {"job_id": [ids["job"], ids["footage_job"]], "evaluation_id": [ids["evaluation"]],
            "preview_id": [ids["preview"]], "calibration_id": [ids["calibration"]], "fit_id": [ids["fit"]],
            "asset_id": [ids["image"], ids["mesh"]], "index": [0, 1], "name": FILE_NAMES,
            "footage_id": [ids["footage"]]}


def valid_bodies() -> dict[tuple[str, str], dict]:
    """(method, path) → a body the operation accepts: the stateful run draws it beside generated ones,
    so that its POSTs succeed and their links are followed (random job requests almost never pass
    the request model's cross-field rules)."""
    import numpy as np

    files = {key: {name: part[1] for name, part in body["files"].items()} for key, body in multipart_bodies().items()}
    image = png(np.full((H, W, 3), 77, np.uint8))
    return {("POST", "/v1/jobs"): small_request(),
            ("POST", "/v1/previews"): {"request": small_request(), "frame_index": 0},
            ("POST", "/v1/assets"): {"file": image},
            ("POST", "/v1/footage"): {"file": small_video()},
            ("POST", "/v1/calibrations"): {"files": [png(np.full((48, 64), 40 * k, np.uint8)) for k in range(3)],
                                           "pattern_cols": 7, "pattern_rows": 5, "square_size_m": 0.03},
            ("POST", "/v1/jobs/{job_id}/footage"): files[("post", "/v1/jobs/{job_id}/footage")],
            ("POST", "/v1/jobs/{job_id}/evaluate"): files[("post", "/v1/jobs/{job_id}/evaluate")]}


@pytest.fixture(scope="module")
def api_schema(redis_server, tmp_path_factory):
    from service.app import create_app

    redis_server.client().flushall()
    data = tmp_path_factory.mktemp("data")
    app = create_app(Settings(REDIS_URL=redis_server.url, SHADOWGT_DATA_DIR=data,
                              SHADOWGT_MAX_ACTIVE_JOBS_PER_KEY=10_000))
    worker = start_worker(stack_env(redis_server.url, data), log=data / "worker.log")
    try:
        ids = make_objects(TestClient(app), {})
    finally:
        stop_process(worker)  # the fuzzer's own jobs stay queued: nothing it asks for is rendered
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    seeds = seeded_path_parameters(ids)

    @schema.hook
    def flatmap_path_parameters(context, path_parameters):
        if not path_parameters or context.operation.method.upper() == "DELETE":
            return st.just(path_parameters)  # a purge would take the real objects from the other operations
        return st.fixed_dictionaries({k: st.sampled_from([v, *seeds.get(k, [])]) for k, v in path_parameters.items()})

    bodies = valid_bodies()
    schema.snapshot = ServiceSnapshot(redis_server, data, tmp_path_factory.mktemp("data-snapshot"))

    @schema.hook
    def flatmap_case(context, case):
        valid = bodies.get((case.operation.method.upper(), case.operation.path))
        if (valid is None or case.meta is None or case.meta.phase.name is not TestPhase.STATEFUL
                or case.meta.generation.mode.is_negative):
            return st.just(case)

        def pick(use_valid: bool):
            if use_valid:
                case.body = copy.deepcopy(valid)
            return case

        return st.booleans().map(pick)

    return schema


class ServiceSnapshot:
    """The service's state (Redis and the data directory) as the real objects left it, put back
    before every stateful scenario. Hypothesis replays a scenario's choices and requires the same
    rules to be enabled each time; which are depends on what the POSTs answered (an asset uploaded
    again answers 200, not 201), so state left by an earlier scenario made the run flaky
    (FlakyStrategyDefinition). The real objects stay, so path parameters drawn from them still
    reach their files and results."""

    def __init__(self, redis_server, data, copy_dir):
        self.conn, self.data, self.copy_dir = redis_server.client(), data, copy_dir
        self.keys = [(k, max(self.conn.pttl(k), 0), self.conn.dump(k)) for k in self.conn.scan_iter()]
        shutil.copytree(data, copy_dir, dirs_exist_ok=True)

    def restore(self) -> None:
        self.conn.flushall()
        for key, ttl_ms, value in self.keys:
            self.conn.restore(key, ttl_ms, value, replace=True)
        for child in self.data.iterdir():
            shutil.rmtree(child) if child.is_dir() else child.unlink()
        shutil.copytree(self.copy_dir, self.data, dirs_exist_ok=True)


schema = schemathesis.pytest.from_fixture("api_schema")


@schema.parametrize()
@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
def test_api_conforms_to_its_schema(case):
    case.call_and_validate(excluded_checks=EXCLUDED, timeout=REQUEST_TIMEOUT_S)


def test_the_links_lead_from_each_new_object_to_where_it_is_used(api_schema):
    links = {(op.method.upper(), op.path): op.definition.raw["responses"] for op in
             (r.ok() for r in api_schema.get_all_operations())}
    def targets(method, path, status):
        return {link["operationId"] for link in links[(method, path)][status].get("links", {}).values()}
    ops = {(op.method.upper(), op.path): op.definition.raw["operationId"] for op in
           (r.ok() for r in api_schema.get_all_operations())}
    assert {ops[("GET", "/v1/jobs/{job_id}/frames/{index}/footage-overlay.png")], ops[("POST", "/v1/jobs/{job_id}/evaluate")],
            ops[("POST", "/v1/jobs/{job_id}/footage")]} <= targets("POST", "/v1/jobs", "202")
    assert ops[("GET", "/v1/jobs/{job_id}/evaluations/{evaluation_id}")] in targets("POST", "/v1/jobs/{job_id}/evaluate", "202")
    assert ops[("GET", "/v1/previews/{preview_id}/{name}")] in targets("POST", "/v1/previews", "202")


def test_linked_operations_conform_to_the_schema(api_schema):
    class Workflow(api_schema.as_state_machine()):
        def setup(self):
            api_schema.snapshot.restore()

        def get_call_kwargs(self, case):
            return {**super().get_call_kwargs(case), "timeout": REQUEST_TIMEOUT_S}

        def validate_response(self, response, case, additional_checks=None, **kwargs):
            case.validate_response(response, excluded_checks=EXCLUDED_STATEFUL, additional_checks=additional_checks,
                                   transport_kwargs=kwargs)

    Workflow.run(settings=settings(max_examples=20, stateful_step_count=6, deadline=None,
                                   suppress_health_check=list(HealthCheck)))
