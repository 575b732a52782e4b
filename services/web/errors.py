"""Domain errors -> HTTP for every service, in one place, with one body: `ErrorResponse`
(`{"error": {"code", "message", "fields"?}}`).

422 bad input (naming each field; a body that is not JSON is one too, at `loc` ["body"]), 404 unknown
(routes too), 405 wrong method, 401 no key, 503 a dependency unavailable or the service still starting
(both with Retry-After). A service adds its own mapping (`classify`) for errors only it knows, e.g. the
planner's kg_api failures.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field
from starlette.exceptions import HTTPException as StarletteHTTPException

from kg_schema.errors import BadInput, ConfigError, EventKGError, MigrationError, NotFound, StoreUnavailable

log = logging.getLogger(__name__)


class InvalidField(BadInput):
    """Input that passed the schema but breaks a runtime rule (e.g. the max text length setting).

    `loc` is the whole location, as FastAPI's validation names it: where the value came from first
    (`body`, `query`, `path`), then the field (`("body", "queries", 1, "text")`, `("query", "after")`).
    """

    def __init__(self, loc: tuple[str | int, ...], message: str):
        super().__init__(f"{'.'.join(map(str, loc))}: {message}")
        self.loc = loc
        self.reason = message


class Unauthorized(EventKGError):
    """The API key is required and missing or wrong."""


class ServiceStarting(EventKGError):
    """The service's lifespan has not finished: try again shortly."""


class ErrorDetail(BaseModel):
    code: str = Field(description="bad_input | not_found | method_not_allowed | unauthorized | store_unavailable "
                      "| starting | kg_api_unavailable | ...")
    message: str
    fields: list[dict[str, Any]] | None = Field(
        default=None, description="for bad input: each offending field's location (`loc`) and message (`msg`)")


class ErrorResponse(BaseModel):
    error: ErrorDetail


#: (status, code, message) for an error a service maps itself, or None to use the common mapping.
Classifier = Callable[[EventKGError], tuple[int, str, str] | None]


def error_body(code: str, message: str, fields: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    error: dict[str, Any] = {"code": code, "message": message}
    if fields is not None:
        error["fields"] = fields
    return {"error": error}


def status_of(exc: EventKGError) -> tuple[int, str]:
    if isinstance(exc, BadInput):
        return 422, "bad_input"
    if isinstance(exc, NotFound):
        return 404, "not_found"
    if isinstance(exc, Unauthorized):
        return 401, "unauthorized"
    if isinstance(exc, ServiceStarting):
        return 503, "starting"
    if isinstance(exc, StoreUnavailable | MigrationError):
        return 503, "store_unavailable"
    if isinstance(exc, ConfigError):
        return 500, "config_error"
    return 500, "internal_error"


def install_error_handlers(app: FastAPI, retry_after_s: int, classify: Classifier | None = None) -> None:
    async def domain_error(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, EventKGError)
        mapped = classify(exc) if classify is not None else None
        status, code, message = mapped or (*status_of(exc), str(exc))
        fields = [{"loc": list(exc.loc), "msg": exc.reason}] if isinstance(exc, InvalidField) else None
        headers = {}
        if status == 503:
            headers["Retry-After"] = str(retry_after_s)
            metrics = getattr(request.app.state, "metrics", None)  # kg_api counts store errors
            if metrics is not None:
                metrics.store_errors.labels(kind=type(exc).__name__).inc()
        elif status == 401:
            headers["WWW-Authenticate"] = "Bearer"
        if status >= 500:
            log.warning("%s %s: %s", request.method, request.url.path, message)
        return JSONResponse(error_body(code, message, fields), status_code=status, headers=headers)

    async def validation_error(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, RequestValidationError)
        fields = [{"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")}
                  for e in exc.errors()]
        names = ", ".join(".".join(str(p) for p in f["loc"]) for f in fields)
        return JSONResponse(error_body("bad_input", f"invalid request: {names}", fields), status_code=422)

    async def http_error(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, StarletteHTTPException)
        if exc.status_code == 400:
            # FastAPI's answer to a body it cannot decode (not UTF-8, say); malformed JSON is already a
            # 422, and every operation with a body documents 422: one answer for both.
            fields = [{"loc": ["body"], "msg": f"{exc.detail}: not a JSON document", "type": "json_invalid"}]
            return JSONResponse(error_body("bad_input", "invalid request: body", fields), status_code=422)
        code = {404: "not_found", 405: "method_not_allowed"}.get(exc.status_code, "http_error")
        return JSONResponse(error_body(code, str(exc.detail)), status_code=exc.status_code,
                            headers=getattr(exc, "headers", None))

    app.add_exception_handler(EventKGError, domain_error)
    app.add_exception_handler(RequestValidationError, validation_error)
    app.add_exception_handler(StarletteHTTPException, http_error)
