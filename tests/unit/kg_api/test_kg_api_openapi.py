"""docs/openapi.json is the clients' contract: it must be exactly what the app serves."""

from __future__ import annotations

import json

from kg_schema.paths import PROJECT_ROOT
from services.kg_api.app import create_app
from services.kg_api.settings import KgApiSettings
from services.web.openapi import openapi_json

COMMITTED = PROJECT_ROOT / "docs" / "openapi.json"
REGENERATE = "eventkg serve kg-api --print-openapi > docs/openapi.json"


def test_committed_openapi_equals_the_apps_schema() -> None:
    app = create_app(KgApiSettings(_env_file=None))  # type: ignore[call-arg]
    current = json.loads(openapi_json(app))
    committed = json.loads(COMMITTED.read_text(encoding="utf-8"))
    assert committed == current, f"docs/openapi.json is stale: run `{REGENERATE}`"


def test_the_schema_does_not_depend_on_settings() -> None:
    plain = create_app(KgApiSettings(_env_file=None)).openapi()  # type: ignore[call-arg]
    configured = create_app(KgApiSettings(_env_file=None, api_key="k", cors_origins=["http://x"],  # type: ignore[call-arg,arg-type]
                                          max_text_length=10)).openapi()
    assert plain == configured


def test_every_route_and_field_is_documented() -> None:
    schema = create_app(KgApiSettings(_env_file=None)).openapi()  # type: ignore[call-arg]
    assert set(schema["paths"]) == {
        "/healthz", "/readyz", "/metrics", "/v1/retrieve", "/v1/retrieve/batch", "/v1/retrieve/start",
        "/v1/events/{uid}", "/v1/tasks", "/v1/tasks/{uid}", "/v1/plans", "/v1/concepts/{key}/next", "/v1/stats"}
    for name in ("RetrieveRequest", "BatchRetrieveRequest", "StartRequest"):
        model = schema["components"]["schemas"][name]
        assert model.get("examples"), name
        for field, spec in model["properties"].items():
            assert spec.get("description"), f"{name}.{field} has no description"
