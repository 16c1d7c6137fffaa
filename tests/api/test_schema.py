"""Schemathesis against the served OpenAPI schema: generated requests, valid (positive) and invalid
(negative), to every operation, as the instructor and as a student, never get a 5xx. Bounded to a few
examples per operation.

Hypothesis drives each operation's strategy inside the test (schemathesis' own pytest loader,
`from_fixture`, fails under pytest 9: it sets `node._nodeid`, which pytest no longer has)."""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis.generation.modes import GenerationMode

from ._server import INSTRUCTOR_TOKEN, Server, new_student

EXAMPLES_PER_OPERATION = 20


@pytest.fixture(scope="module")
def fuzzed(tmp_path_factory):
    with Server(tmp_path_factory.mktemp("schema") / "data", GRADER_WORKERS="1", GRADER_TIMEOUT_S="5") as s:
        yield s


@pytest.fixture(scope="module")
def api_schema(fuzzed):
    return schemathesis.openapi.from_url(f"{fuzzed.url}/openapi.json")


@pytest.mark.parametrize("mode", [GenerationMode.POSITIVE, GenerationMode.NEGATIVE])
@pytest.mark.parametrize("role", ["instructor", "student"])
def test_no_server_errors(api_schema, fuzzed, role, mode, unique):
    # a new student each time: the instructor's runs replace tokens of random student ids
    token = INSTRUCTOR_TOKEN if role == "instructor" else new_student(fuzzed, unique("fuzzed"))
    headers = {"Authorization": f"Bearer {token}"}
    operations = [result.ok() for result in api_schema.get_all_operations()]
    assert len(operations) >= 10
    exercised = 0
    for operation in operations:
        @given(case=operation.as_strategy(generation_mode=mode))
        @settings(max_examples=EXAMPLES_PER_OPERATION, deadline=None, derandomize=True, database=None,
                  suppress_health_check=list(HealthCheck))
        def no_5xx(case):
            response = case.call(headers=headers, timeout=30)
            assert response.status_code < 500, (f"{case.method} {case.formatted_path}: {response.status_code} "
                                                f"{response.text[:500]}\n{fuzzed.output(3000)}")

        try:
            no_5xx()
        except Unsatisfiable:  # negative mode: nothing to make invalid (e.g. GET /healthz takes no input)
            assert mode is GenerationMode.NEGATIVE
            continue
        exercised += 1
    assert exercised >= len(operations) // 2
