"""Fuzz every operation of the OpenAPI schema (schemathesis): no 5xx, responses match the schema.

The app under test refuses long runs (max_duration_s 0.5 s, small queue), so
fuzzed POST /api/runs cannot pile up simulations. Its lifespan starts with
the first fuzzed request and is shut down at the end of this module.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import (
    allow_header_conformance,
    positive_data_acceptance,
    unsupported_method,
)
from schemathesis.python import asgi

from server.app import create_app
from server.settings import Settings

pytestmark = pytest.mark.slow

_DATA = Path(tempfile.mkdtemp(prefix="pa10-servo-fuzz-"))
APP = create_app(
    Settings(
        data_dir=_DATA,
        web_dir=None,
        max_duration_s=0.5,
        max_samples=20,
        max_parallel=1,
        max_queue=1,
        shutdown_timeout_s=20.0,
    )
)
schema = schemathesis.openapi.from_dict(APP.openapi())
schema.app = APP

EXCLUDED = [
    # the server's limits (max_duration_s 0.5 s here) refuse schema-valid runs with 422 by design
    positive_data_acceptance,
    # Starlette's 405 lists only the methods of the first route on a path in `Allow`
    allow_header_conformance,
    unsupported_method,
]


@pytest.fixture(scope="module", autouse=True)
def _stop_the_app() -> Iterator[None]:
    yield
    asgi.shutdown_lifespans()  # stops the runs and closes the store
    shutil.rmtree(_DATA, ignore_errors=True)


@schema.parametrize()
@settings(max_examples=30, deadline=None, suppress_health_check=list(HealthCheck))
def test_no_operation_answers_5xx(case: schemathesis.Case) -> None:
    case.call_and_validate(excluded_checks=EXCLUDED)
