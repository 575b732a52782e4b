"""docs/openapi-planner.json is the planner clients' contract: it must be exactly what the app serves."""

from __future__ import annotations

import json

from kg_schema.paths import PROJECT_ROOT
from services.planner.app import create_app
from services.planner.settings import PlannerSettings
from services.web.openapi import openapi_json

COMMITTED = PROJECT_ROOT / "docs" / "openapi-planner.json"
REGENERATE = "eventkg serve planner --print-openapi > docs/openapi-planner.json"


def _app():
    return create_app(PlannerSettings(_env_file=None, plan_model=False))  # type: ignore[call-arg]


def test_committed_planner_openapi_equals_the_apps_schema() -> None:
    current = json.loads(openapi_json(_app()))
    committed = json.loads(COMMITTED.read_text(encoding="utf-8"))
    assert committed == current, f"docs/openapi-planner.json is stale: run `{REGENERATE}`"


def test_every_planner_route_documents_the_error_envelope() -> None:
    schema = _app().openapi()
    assert set(schema["paths"]) == {"/healthz", "/readyz", "/v1/plan/next", "/v1/plan/replan"}
    for path in ("/v1/plan/next", "/v1/plan/replan"):
        responses = schema["paths"][path]["post"]["responses"]
        for status in ("422", "503"):
            ref = responses[status]["content"]["application/json"]["schema"]["$ref"]
            assert ref.endswith("/ErrorResponse"), (path, status)
