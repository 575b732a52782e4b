"""docs/openapi-web.json is the page's contract (the front end's types are generated from it): it must
be exactly what the app serves, and every route must document the error envelope."""

from __future__ import annotations

import json

from kg_schema.paths import PROJECT_ROOT
from services.web.openapi import openapi_json
from services.webapp.app import create_app
from services.webapp.settings import WebSettings

COMMITTED = PROJECT_ROOT / "docs" / "openapi-web.json"
REGENERATE = ("eventkg serve web --print-openapi > docs/openapi-web.json, then `npm run generate` in "
              "services/webapp/frontend")


def _app():  # type: ignore[no-untyped-def]
    return create_app(WebSettings(_env_file=None))  # type: ignore[call-arg]


def test_committed_web_openapi_equals_the_apps_schema() -> None:
    committed = json.loads(COMMITTED.read_text(encoding="utf-8"))
    assert committed == json.loads(openapi_json(_app())), f"docs/openapi-web.json is stale: run `{REGENERATE}`"


def test_every_web_route_documents_the_error_envelope() -> None:
    schema = _app().openapi()
    assert set(schema["paths"]) == {"/healthz", "/readyz", "/v1/retrieve", "/v1/retrieve/start", "/v1/events/{uid}",
                                    "/v1/concepts/{key}/next", "/v1/plan", "/v1/status", "/v1/files",
                                    "/v1/scans/{scan}"}
    for path, operations in schema["paths"].items():
        if not path.startswith("/v1/"):
            continue
        for operation in operations.values():
            for status in ("422", "503"):
                ref = operation["responses"][status]["content"]["application/json"]["schema"]["$ref"]
                assert ref.endswith("/ErrorResponse"), (path, status)
