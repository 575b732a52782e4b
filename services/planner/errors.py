"""Errors -> HTTP in one place: 422 bad input naming the fields, 503 when the knowledge service (or
the configured LLM, for a policy that cannot fall back) is unavailable."""

from __future__ import annotations

import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from kg_schema.errors import BadInput, EventKGError, NotFound, StoreUnavailable
from services.kg_api.client import KgApiError

log = logging.getLogger(__name__)
RETRY_AFTER_S = 5


def _body(code: str, message: str, fields: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    error: dict[str, Any] = {"code": code, "message": message}
    if fields is not None:
        error["fields"] = fields
    return {"error": error}


def install_error_handlers(app: FastAPI, kg_api_url: str) -> None:
    async def domain_error(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, EventKGError)
        if isinstance(exc, StoreUnavailable):
            log.warning("%s %s: knowledge service unavailable: %s", request.method, request.url.path, exc)
            return JSONResponse(_body("kg_api_unavailable", f"the knowledge service at {kg_api_url} is "
                                      f"unavailable: {exc}"), status_code=503,
                                headers={"Retry-After": str(RETRY_AFTER_S)})
        if isinstance(exc, BadInput):
            return JSONResponse(_body("bad_input", str(exc)), status_code=422)
        if isinstance(exc, NotFound):
            return JSONResponse(_body("not_found", str(exc)), status_code=404)
        log.warning("%s %s: %s", request.method, request.url.path, exc)
        code = "kg_api_error" if isinstance(exc, KgApiError) else "internal_error"
        return JSONResponse(_body(code, str(exc)), status_code=502 if code == "kg_api_error" else 500)

    async def validation_error(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, RequestValidationError)
        fields = [{"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")}
                  for e in exc.errors()]
        names = ", ".join(".".join(str(p) for p in f["loc"]) for f in fields)
        return JSONResponse(_body("bad_input", f"invalid request: {names}", fields), status_code=422)

    app.add_exception_handler(EventKGError, domain_error)
    app.add_exception_handler(RequestValidationError, validation_error)
