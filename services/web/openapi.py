"""A service's OpenAPI document as committed in docs/ (`eventkg serve <service> --print-openapi`)."""

from __future__ import annotations

import json

from fastapi import FastAPI


def openapi_json(app: FastAPI) -> str:
    return json.dumps(app.openapi(), indent=2, ensure_ascii=False) + "\n"
