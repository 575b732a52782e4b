"""docs/openapi.json is the clients' contract: it must be exactly what the app serves."""

from __future__ import annotations

import json
from typing import Any

import jsonschema
import pytest
from pydantic import ValidationError

from kg_schema.paths import PROJECT_ROOT
from services.kg_api.app import create_app
from services.kg_api.schemas import BatchRetrieveRequest, RetrieveRequest, StartRequest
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
        "/v1/events/{uid}", "/v1/tasks", "/v1/tasks/{uid}", "/v1/plans", "/v1/concepts/{key}/next",
        "/v1/concepts/{key}/ends", "/v1/stats"}
    models = schema["components"]["schemas"]
    for name in ("RetrieveRequest", "BatchRetrieveRequest", "StartRequest"):
        assert models[name].get("examples"), name
    for name in ("RetrieveFused", "RetrieveSeparate", "StartFused", "StartSeparate", "BatchRetrieveRequest"):
        for field, spec in models[name]["properties"].items():
            assert spec.get("description"), f"{name}.{field} has no description"


def test_the_key_is_declared_as_optional_on_every_v1_operation() -> None:
    # A key only when EVENTKG_API_KEY is set: `{}` (none) is one of the alternatives, so a client
    # generated from the document does not believe one is required.
    schema = create_app(KgApiSettings(_env_file=None)).openapi()  # type: ignore[call-arg]
    for path, operations in schema["paths"].items():
        for method, operation in operations.items():
            if path.startswith("/v1/"):
                assert operation["security"] == [{"APIKeyHeader": []}, {"HTTPBearer": []}, {}], (method, path)
            else:
                assert "security" not in operation, (method, path)


def _valid_by_schema(name: str, body: Any) -> bool:
    document = create_app(KgApiSettings(_env_file=None)).openapi()  # type: ignore[call-arg]
    validator = jsonschema.Draft202012Validator({"$ref": f"#/components/schemas/{name}", **document})
    return validator.is_valid(body)


def _valid_by_service(model: type[Any], body: Any) -> bool:
    try:
        model.model_validate(body)
    except ValidationError:
        return False
    return True


BODIES = [  # (schema name, body): the mode/dataset combinations, each valid or not
    ("RetrieveRequest", {"text": "go"}),
    ("RetrieveRequest", {"text": "go", "mode": "fused"}),
    ("RetrieveRequest", {"text": "go", "mode": "fused", "dataset": None}),
    ("RetrieveRequest", {"text": "go", "mode": "fused", "dataset": "r2r"}),
    ("RetrieveRequest", {"text": "go", "dataset": "r2r"}),
    ("RetrieveRequest", {"text": "go", "mode": "separate", "dataset": "r2r"}),
    ("RetrieveRequest", {"text": "go", "mode": "separate"}),
    ("RetrieveRequest", {"text": "go", "mode": "separate", "dataset": None}),
    ("RetrieveRequest", {"text": "go", "mode": "separate", "dataset": "habitat"}),
    ("RetrieveRequest", {"text": "go", "mode": "both", "dataset": "r2r"}),
    ("RetrieveRequest", {"text": "go", "mode": None}),
    ("RetrieveRequest", {"text": "go", "k": 3, "successors": 0, "colour": "red"}),
    ("RetrieveRequest", {"text": "go", "k": 3, "successors": 0}),
    ("RetrieveRequest", {"text": "go", "successors": False}),  # lax pydantic would read 0
    ("RetrieveRequest", {"text": "go", "k": "3"}),
    ("RetrieveRequest", {"text": "go", "k": 3.0, "successors": 47.0}),  # JSON Schema integers
    ("RetrieveRequest", {"text": "go", "k": 3.5}),
    ("StartRequest", {"task": "clean the mug", "chains": 0}),  # lax pydantic would read false
    ("StartRequest", {"task": "clean the mug"}),
    ("StartRequest", {"task": "clean the mug", "chains": True, "dataset": "alfred"}),
    ("StartRequest", {"task": "clean the mug", "mode": "separate", "dataset": "alfred", "chains": True}),
    ("StartRequest", {"task": "clean the mug", "mode": "separate"}),
    ("BatchRetrieveRequest", {"queries": [{"text": "a"}, {"text": "b", "mode": "separate", "dataset": "reverie"}]}),
    ("BatchRetrieveRequest", {"queries": [{"text": "a"}, {"text": "b", "mode": "fused", "dataset": "reverie"}]}),
]
MODELS = {"RetrieveRequest": RetrieveRequest, "StartRequest": StartRequest,
          "BatchRetrieveRequest": BatchRetrieveRequest}


@pytest.mark.parametrize(("name", "body"), BODIES, ids=[json.dumps(b) for _, b in BODIES])
def test_the_schema_states_the_mode_dataset_rule_the_service_applies(name: str, body: Any) -> None:
    assert _valid_by_schema(name, body) == _valid_by_service(MODELS[name], body)
