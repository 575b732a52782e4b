"""The web app's errors on top of the shared envelope (services.web.errors): what kg_api and the planner
answered, as the page needs it, and a file the page cannot open.

- kg_api unreachable or 503: 503 `kg_api_unavailable`, "knowledge service unavailable" (the page's
  banner, which clears itself once kg_api answers again); the planner the same, `planner_unavailable`,
  except when it is the planner's own knowledge service that is down (`kg_api_unavailable`);
- their 422: a 422 with their message and fields (what the page sent was refused there);
- their 404: a 404; anything else they answer: 502 `kg_api_error` / `planner_error`;
- a file that cannot be read: 422 `bad_file`, naming the file and the record.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse

from kg_schema.errors import EventKGError
from services.kg_api.client import KgApiError
from services.planner.client import PlannerError
from services.web.errors import error_body, install_error_handlers
from services.web.http_client import ServiceError
from services.webapp.files import BadFile

KG_UNAVAILABLE = "knowledge service unavailable"
PLANNER_UNAVAILABLE = "planner unavailable"


def _downstream(exc: ServiceError) -> tuple[int, str, str, list[dict[str, Any]] | None]:
    """(status, code, message, fields) of what a service answered."""
    name = "kg_api" if isinstance(exc, KgApiError) else "planner"
    if exc.status is None or exc.status == 503:
        if isinstance(exc, PlannerError) and exc.code != "kg_api_unavailable":
            return 503, "planner_unavailable", f"{PLANNER_UNAVAILABLE}: {exc}", None
        return 503, "kg_api_unavailable", f"{KG_UNAVAILABLE}: {exc}", None
    if exc.status == 422:
        body = exc.body if isinstance(exc.body, dict) else {}
        fields = body.get("error", {}).get("fields")
        return 422, "bad_input", f"the {name} refused the request: {exc}", fields if isinstance(fields, list) else None
    if exc.status == 404:
        return 404, "not_found", str(exc), None
    return 502, f"{name}_error", f"the {name} failed: {exc}", None


def install_web_error_handlers(app: FastAPI, retry_after_s: int) -> None:
    def classify(exc: EventKGError) -> tuple[int, str, str] | None:
        return (422, "bad_file", str(exc)) if isinstance(exc, BadFile) else None

    install_error_handlers(app, retry_after_s, classify)

    async def downstream_error(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, ServiceError)
        status, code, message, fields = _downstream(exc)
        headers = {"Retry-After": str(retry_after_s)} if status == 503 else None
        return JSONResponse(error_body(code, message, fields), status_code=status, headers=headers)

    # More specific than the envelope's EventKGError handler, so it answers for both clients' errors.
    app.add_exception_handler(ServiceError, downstream_error)
