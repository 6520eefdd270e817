"""Property-based tests from the OpenAPI schema: no 5xx, every response documented."""

from __future__ import annotations

import pytest
import schemathesis
import schemathesis.specs.openapi.checks as oc
from hypothesis import HealthCheck, settings

from shadowgt.settings import Settings


@pytest.fixture(scope="module")
def api_schema(redis_server, tmp_path_factory):
    from service.app import create_app

    redis_server.client().flushall()
    app = create_app(Settings(REDIS_URL=redis_server.url, SHADOWGT_DATA_DIR=tmp_path_factory.mktemp("data"),
                              SHADOWGT_MAX_ACTIVE_JOBS_PER_KEY=10_000))
    return schemathesis.openapi.from_asgi("/openapi.json", app)


schema = schemathesis.pytest.from_fixture("api_schema")


# The schema cannot say everything the request model checks (IANA zones, cross-field rules),
# so a schema-valid request may rightly get a 422 naming its field: positive-data acceptance
# is not asserted. Everything else is: no 5xx, documented status codes, content types,
# response bodies and headers.
EXCLUDED = [oc.positive_data_acceptance]


@schema.parametrize()
@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
def test_api_conforms_to_its_schema(case):
    case.call_and_validate(excluded_checks=EXCLUDED)
