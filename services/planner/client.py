"""Python clients of the planner service: `PlannerClient` (sync) and `AsyncPlannerClient`, typed with
the planner's own wire models (services.planner.schemas).

A plan request changes nothing on the planner (the same request is answered from the same knowledge),
so /v1/plan/next and /v1/plan/replan are retried like kg_api's reads, by the shared send loop and
`RetryPolicy` of services.web.http_client: on 503 (honouring Retry-After, capped), on connection
errors and timeouts, and on 503 `overloaded` within the policy's wait budget. Errors arrive as domain
errors: `PlannerBadInput` (a BadInput, 422, `fields` in `body`), `PlannerUnavailable` (a
StoreUnavailable: unreachable, or 503 after the retries; `code` says which: `kg_api_unavailable` when
the planner answers and its knowledge service does not, `starting`, `overloaded`), `PlannerError`
for anything else (502 `kg_api_error`: kg_api answered with an error).

    with PlannerClient("http://127.0.0.1:8300") as planner:
        answer = planner.next(PlanRequest(task="put a clean apple in the fridge", mode="planS"))
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import httpx

from kg_schema.errors import BadInput, NotFound, StoreUnavailable
from services.planner.schemas import PlanRequest, PlanResponse, ReplanRequest
from services.web.health import Health, Readiness
from services.web.http_client import AsyncJsonClient, Call, ErrorKinds, JsonClient, RetryPolicy, ServiceError

__all__ = ["DEFAULT_URL", "AsyncPlannerClient", "PlannerBadInput", "PlannerClient", "PlannerError",
           "PlannerNotFound", "PlannerUnavailable", "RetryPolicy"]

DEFAULT_URL = "http://127.0.0.1:8300"
DEFAULT_TIMEOUT_S = 30.0  # the llm policy may wait on a chat endpoint for most of this


class PlannerError(ServiceError):
    pass


class PlannerBadInput(PlannerError, BadInput):
    pass


class PlannerNotFound(PlannerError, NotFound):
    pass


class PlannerUnavailable(PlannerError, StoreUnavailable):
    pass


ERRORS = ErrorKinds("planner", PlannerError, PlannerUnavailable, {404: PlannerNotFound, 422: PlannerBadInput})


def _body(request: PlanRequest | Mapping[str, Any]) -> dict[str, Any]:
    """A model as the planner reads it (unset fields left out, so the planner's defaults apply); a
    mapping as given, for the planner to validate (a bad field is its 422, naming the field)."""
    if isinstance(request, PlanRequest):
        return request.model_dump(mode="json", exclude_unset=True)
    return dict(request)


class _Requests:
    """The calls of the API; the two clients only differ in how they send them."""

    @staticmethod
    def next(request: PlanRequest | Mapping[str, Any]) -> Call[PlanResponse]:
        return Call("POST", "/v1/plan/next", PlanResponse, json=_body(request))

    @staticmethod
    def replan(request: ReplanRequest | Mapping[str, Any]) -> Call[PlanResponse]:
        return Call("POST", "/v1/plan/replan", PlanResponse, json=_body(request))

    @staticmethod
    def health() -> Call[Health]:
        return Call("GET", "/healthz", Health, retry=False)

    @staticmethod
    def ready() -> Call[Readiness]:
        # Not ready is an answer, not an error: no retry, and the 503 body is returned.
        return Call("GET", "/readyz", Readiness, retry=False, ok_statuses=(200, 503))


def _base_url(base_url: str | None) -> str:
    return base_url or os.environ.get("EVENTKG_PLANNER_URL", DEFAULT_URL)


class PlannerClient(JsonClient):
    """Sync client. base_url defaults to EVENTKG_PLANNER_URL, else http://127.0.0.1:8300."""

    errors = ERRORS

    def __init__(self, base_url: str | None = None, *, timeout: float = DEFAULT_TIMEOUT_S,
                 retry: RetryPolicy | None = None, transport: httpx.BaseTransport | None = None) -> None:
        super().__init__(_base_url(base_url), timeout=timeout, retry=retry, transport=transport)

    def next(self, request: PlanRequest | Mapping[str, Any]) -> PlanResponse:
        """POST /v1/plan/next: the next subtask of the task (or done)."""
        return self._send(_Requests.next(request))

    def replan(self, request: ReplanRequest | Mapping[str, Any]) -> PlanResponse:
        """POST /v1/plan/replan: another subtask for the step whose `failed_subtask` failed."""
        return self._send(_Requests.replan(request))

    def health(self) -> Health:
        return self._send(_Requests.health())

    def ready(self) -> Readiness:
        """GET /readyz, ready or not (`status`, and each check in `checks`, kg_api's among them)."""
        return self._send(_Requests.ready())


class AsyncPlannerClient(AsyncJsonClient):
    """Async client; the same calls as PlannerClient, awaited."""

    errors = ERRORS

    def __init__(self, base_url: str | None = None, *, timeout: float = DEFAULT_TIMEOUT_S,
                 retry: RetryPolicy | None = None, transport: httpx.AsyncBaseTransport | None = None) -> None:
        super().__init__(_base_url(base_url), timeout=timeout, retry=retry, transport=transport)

    async def next(self, request: PlanRequest | Mapping[str, Any]) -> PlanResponse:
        return await self._send(_Requests.next(request))

    async def replan(self, request: ReplanRequest | Mapping[str, Any]) -> PlanResponse:
        return await self._send(_Requests.replan(request))

    async def health(self) -> Health:
        return await self._send(_Requests.health())

    async def ready(self) -> Readiness:
        return await self._send(_Requests.ready())
