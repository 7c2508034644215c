"""Property-based API fuzzing: schemathesis against the app's own /openapi.json (real uvicorn).

Every operation, with the token: never a 5xx, status codes, content types,
headers and bodies as the schema documents them, and auth really enforced
(``ignored_auth``: the same request without the token is refused).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis import checks

from tests.api.conftest import LiveServer, start_server

TOKEN = "fuzz-token"


@pytest.fixture(scope="module")
def fuzz_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    tmp: Path = tmp_path_factory.mktemp("fuzz")
    srv = start_server(tmp, api_token=TOKEN, protect_reads=True)
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def api_schema(fuzz_server: LiveServer) -> Any:
    return schemathesis.openapi.from_url(f"{fuzz_server.url}/openapi.json")


CHECKS = [
    checks.not_a_server_error,
    checks.status_code_conformance,
    checks.content_type_conformance,
    checks.response_schema_conformance,
    checks.response_headers_conformance,
    checks.ignored_auth,
]


def test_api_conforms(api_schema: Any, fuzz_server: LiveServer) -> None:
    """Each operation in turn (schemathesis' pytest plugin does not run on pytest 9)."""
    labels = []
    for result in api_schema.get_all_operations():
        operation = result.ok()
        labels.append(operation.label)

        @given(case=operation.as_strategy())
        @settings(
            max_examples=40,
            deadline=None,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
            derandomize=True,
        )
        def run(case: Any) -> None:
            case.call_and_validate(
                base_url=fuzz_server.url,
                headers={"Authorization": f"Bearer {TOKEN}"},
                checks=CHECKS,
                timeout=20,
            )

        run()
    assert len(labels) == 14, labels  # every operation of the 11 paths
