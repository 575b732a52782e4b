"""The planner's own error mapping on top of the shared envelope (services.web.errors): a kg_api
outage is a 503 naming the knowledge service; any other kg_api failure is a 502."""

from __future__ import annotations

from fastapi import FastAPI

from kg_schema.errors import BadInput, EventKGError, NotFound, StoreUnavailable
from services.kg_api.client import KgApiError
from services.web.errors import ServiceStarting, install_error_handlers


def install_planner_error_handlers(app: FastAPI, kg_api_url: str, retry_after_s: int) -> None:
    def classify(exc: EventKGError) -> tuple[int, str, str] | None:
        if isinstance(exc, ServiceStarting):
            return None
        if isinstance(exc, StoreUnavailable):  # the client's KgApiUnavailable, or the LLM policy's
            return 503, "kg_api_unavailable", f"the knowledge service at {kg_api_url} is unavailable: {exc}"
        if isinstance(exc, KgApiError) and not isinstance(exc, BadInput | NotFound):
            return 502, "kg_api_error", str(exc)
        return None

    install_error_handlers(app, retry_after_s, classify)
