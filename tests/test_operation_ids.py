"""Every REST operation has a readable, unique operationId, so generated SDKs
(openapi-python-client, openapi-generator) get function names such as ``simulate`` and
``validate_scenario`` instead of FastAPI's path-derived ``create_simulation_v1_simulations_post``;
and openapi-python-client, when it is installed, generates every operation."""

from __future__ import annotations

import json
import re

import pytest

from service.app import create_app
from service.settings import Settings
from tools.check_generated_client import find_tool, generate, missing_operations, operations, snake

OPERATION_ID = re.compile(r"[a-z][a-zA-Z0-9]*")  # lowerCamelCase: no underscores, as the generators expect


@pytest.fixture(scope="module")
def doc() -> dict:
    return create_app(Settings()).openapi()


def test_every_operation_has_a_unique_camel_case_operation_id(doc):
    ids = [op.get("operationId") for item in doc["paths"].values() for op in item.values()]
    assert len(ids) >= 13  # the routes of service/routes: a route that falls out of the document fails here
    bad = [i for i in ids if i is None or not OPERATION_ID.fullmatch(i)]
    assert bad == [], f"operationIds not lowerCamelCase (set operation_id= on the route): {bad}"
    assert len(set(ids)) == len(ids), sorted(i for i in ids if ids.count(i) > 1)
    assert operations(doc)["simulate"] == "POST /v1/simulations"
    assert operations(doc)["analyzeRecording"] == "POST /v1/recordings/analyze"


def test_snake_is_the_generators_module_name():
    assert snake("validateScenario") == "validate_scenario" and snake("simulate") == "simulate"


def test_openapi_python_client_generates_every_operation(doc, tmp_path):
    tool = find_tool()
    if tool is None:
        pytest.skip("openapi-python-client not installed (tools/check_generated_client.py says how)")
    path = tmp_path / "openapi.json"
    path.write_text(json.dumps(doc))
    run = generate(tool, path, tmp_path / "client")
    assert run.returncode == 0, run.stdout + run.stderr
    assert missing_operations(doc, tmp_path / "client") == []
