"""Python clients of the knowledge service: `KgApiClient` (sync) and `AsyncKgApiClient`, typed with
the service's own response models.

Every call is a read, so it is retried, with exponential backoff, on 503 (honouring Retry-After, capped)
and on connection errors and timeouts; a 503 `overloaded` (the service's admission turning a request
away under load) is retried for up to `RetryPolicy.overload_wait_s` on top, so a batch job slows down
instead of failing when the machine is busy. Errors arrive as the domain errors of kg_schema.errors:
`KgApiBadInput` (a BadInput, 422), `KgApiNotFound` (a NotFound, 404), `KgApiUnavailable` (a
StoreUnavailable, 503 or unreachable after the retries), `KgApiError` for anything else.

    with KgApiClient("http://127.0.0.1:8100") as kg:
        hits = kg.retrieve("pick up the apple", k=5, mode="separate", dataset="alfred").hits
"""

from __future__ import annotations

import asyncio
import os
import random
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar
from urllib.parse import quote

import httpx
from pydantic import BaseModel

from kg_schema.errors import BadInput, EventKGError, NotFound, StoreUnavailable
from services.kg_api.schemas import (
    BatchRetrieveResponse,
    ConceptNextResponse,
    EventResponse,
    PlanPage,
    RetrieveRequest,
    RetrieveResponse,
    StartResponse,
    StatsResponse,
    TaskPage,
    TaskResponse,
)
from services.web.health import Health, Readiness

DEFAULT_URL = "http://127.0.0.1:8100"
M = TypeVar("M", bound=BaseModel)


class KgApiError(EventKGError):
    def __init__(self, message: str, status: int | None = None, code: str | None = None,
                 body: Any = None) -> None:
        super().__init__(message)
        self.status = status
        self.code = code
        self.body = body


class KgApiBadInput(KgApiError, BadInput):
    pass


class KgApiNotFound(KgApiError, NotFound):
    pass


class KgApiUnavailable(KgApiError, StoreUnavailable):
    pass


class KgApiUnauthorized(KgApiError):
    pass


_BY_STATUS: dict[int, type[KgApiError]] = {401: KgApiUnauthorized, 404: KgApiNotFound, 422: KgApiBadInput,
                                           503: KgApiUnavailable}
_RETRYABLE_ERRORS = (httpx.TransportError,)  # connect/read errors and timeouts


@dataclass(frozen=True)
class RetryPolicy:
    retries: int = 3              # attempts after the first
    backoff_s: float = 0.25       # first delay; doubled each attempt, with jitter
    max_backoff_s: float = 5.0    # cap, also on the server's Retry-After
    # Total sleep a call may spend on 503 `overloaded` besides `retries`: back-pressure from the service's
    # admission, which says come back shortly. 0 for a service calling kg_api on a caller's behalf, so
    # the overload travels back up instead of piling up behind it.
    overload_wait_s: float = 30.0

    def delay(self, attempt: int, retry_after: str | None = None) -> float:
        if retry_after is not None:
            try:
                return min(max(float(retry_after), 0.0), self.max_backoff_s)
            except ValueError:
                pass
        base = min(self.backoff_s * (2 ** attempt), self.max_backoff_s)
        return base * random.uniform(0.5, 1.0)


@dataclass(frozen=True)
class _Call(Generic[M]):
    method: str
    path: str
    model: type[M]
    json: Any = None
    params: dict[str, Any] = field(default_factory=dict)
    retry: bool = True
    ok_statuses: tuple[int, ...] = (200,)


class _Attempts:
    """One call's retry state, shared by both clients: after each failed try, the delay before the
    next one, or None to give up."""

    def __init__(self, policy: RetryPolicy, call: _Call[Any]) -> None:
        self.policy, self.call = policy, call
        self.left = policy.retries if call.retry else 0
        self.attempt, self.overload_waited = 0, 0.0

    def _next(self, retry_after: str | None = None) -> float | None:
        if self.left <= 0:
            return None
        self.left -= 1
        self.attempt += 1
        return self.policy.delay(self.attempt - 1, retry_after)

    def after_error(self) -> float | None:
        return self._next()

    def after_response(self, response: httpx.Response) -> float | None:
        if response.status_code != 503 or 503 in self.call.ok_statuses or not self.call.retry:
            return None
        retry_after = response.headers.get("Retry-After")
        if _error(response).code == "overloaded":
            # Jittered, so clients turned away together do not all come back in the same instant.
            wait = self.policy.delay(self.attempt, retry_after) * random.uniform(1.0, 1.5)
            if self.overload_waited + wait <= self.policy.overload_wait_s:
                self.overload_waited += wait
                return wait
        return self._next(retry_after)


def _error(response: httpx.Response) -> KgApiError:
    try:
        body = response.json()
        detail = body.get("error", {}) if isinstance(body, dict) else {}
    except ValueError:
        body, detail = response.text, {}
    message = detail.get("message") or f"HTTP {response.status_code}"
    kind = _BY_STATUS.get(response.status_code, KgApiError)
    return kind(f"{response.request.method} {response.request.url.path}: {message}",
                status=response.status_code, code=detail.get("code"), body=body)


def _decode(call: _Call[M], response: httpx.Response) -> M:
    if response.status_code not in call.ok_statuses:
        raise _error(response)
    return call.model.model_validate_json(response.content)


def _query_body(query: RetrieveRequest | dict[str, Any]) -> dict[str, Any]:
    if isinstance(query, RetrieveRequest):
        return query.model_dump(mode="json", exclude_none=True)
    return dict(query)


def _page_params(dataset: str, split: str, after: str | None, limit: int) -> dict[str, Any]:
    params: dict[str, Any] = {"dataset": dataset, "split": split, "limit": limit}
    if after is not None:
        params["after"] = after
    return params


class _Requests:
    """The calls of the API; the two clients only differ in how they send them."""

    @staticmethod
    def retrieve(text: str, k: int, mode: str, dataset: str | None,
                 successors: int) -> _Call[RetrieveResponse]:
        body = {"text": text, "k": k, "mode": mode, "successors": successors}
        if dataset is not None:
            body["dataset"] = dataset
        return _Call("POST", "/v1/retrieve", RetrieveResponse, json=body)

    @staticmethod
    def retrieve_batch(queries: Sequence[RetrieveRequest | dict[str, Any]]) -> _Call[BatchRetrieveResponse]:
        return _Call("POST", "/v1/retrieve/batch", BatchRetrieveResponse,
                     json={"queries": [_query_body(q) for q in queries]})

    @staticmethod
    def retrieve_start(task: str, k: int, mode: str, dataset: str | None,
                       chains: bool = False) -> _Call[StartResponse]:
        body: dict[str, Any] = {"task": task, "k": k, "mode": mode}
        if dataset is not None:
            body["dataset"] = dataset
        if chains:
            body["chains"] = True
        return _Call("POST", "/v1/retrieve/start", StartResponse, json=body)

    @staticmethod
    def tasks(dataset: str, split: str, after: str | None, limit: int) -> _Call[TaskPage]:
        return _Call("GET", "/v1/tasks", TaskPage, params=_page_params(dataset, split, after, limit))

    @staticmethod
    def plans(dataset: str, split: str, after: str | None, limit: int) -> _Call[PlanPage]:
        return _Call("GET", "/v1/plans", PlanPage, params=_page_params(dataset, split, after, limit))

    @staticmethod
    def event(uid: str, limit: int) -> _Call[EventResponse]:
        return _Call("GET", f"/v1/events/{_quote(uid)}", EventResponse, params={"limit": limit})

    @staticmethod
    def task(uid: str) -> _Call[TaskResponse]:
        return _Call("GET", f"/v1/tasks/{_quote(uid)}", TaskResponse)

    @staticmethod
    def concept_next(key: str, dataset: str, limit: int) -> _Call[ConceptNextResponse]:
        return _Call("GET", f"/v1/concepts/{_quote(key)}/next", ConceptNextResponse,
                     params={"dataset": dataset, "limit": limit})

    @staticmethod
    def stats() -> _Call[StatsResponse]:
        return _Call("GET", "/v1/stats", StatsResponse)

    @staticmethod
    def health() -> _Call[Health]:
        return _Call("GET", "/healthz", Health, retry=False)

    @staticmethod
    def ready() -> _Call[Readiness]:
        # Not ready is an answer, not an error: no retry, and the 503 body is returned.
        return _Call("GET", "/readyz", Readiness, retry=False, ok_statuses=(200, 503))


def _quote(part: str) -> str:
    return quote(part, safe="")


def _headers(api_key: str | None) -> dict[str, str]:
    return {"X-API-Key": api_key} if api_key else {}


def _base_url(base_url: str | None) -> str:
    return base_url or os.environ.get("EVENTKG_KG_API_URL", DEFAULT_URL)


def _api_key(api_key: str | None) -> str | None:
    return api_key if api_key is not None else os.environ.get("EVENTKG_API_KEY") or None


def _sleep(seconds: float) -> None:
    time.sleep(seconds)


async def _async_sleep(seconds: float) -> None:
    # A module-level seam: tests replace this, not asyncio.sleep, which other threads' loops share.
    await asyncio.sleep(seconds)


class KgApiClient:
    """Sync client. base_url defaults to EVENTKG_KG_API_URL, api_key to EVENTKG_API_KEY."""

    def __init__(self, base_url: str | None = None, *, api_key: str | None = None, timeout: float = 10.0,
                 retry: RetryPolicy | None = None, transport: httpx.BaseTransport | None = None) -> None:
        self.retry = retry or RetryPolicy()
        self._http = httpx.Client(base_url=_base_url(base_url), headers=_headers(_api_key(api_key)),
                                  timeout=timeout, transport=transport)

    @property
    def base_url(self) -> str:
        return str(self._http.base_url).rstrip("/")

    def _send(self, call: _Call[M]) -> M:
        attempts = _Attempts(self.retry, call)
        while True:
            try:
                response = self._http.request(call.method, call.path, json=call.json, params=call.params)
            except _RETRYABLE_ERRORS as exc:
                if (delay := attempts.after_error()) is None:
                    raise KgApiUnavailable(f"kg_api at {self._http.base_url} unreachable: {exc}") from exc
            else:
                if (delay := attempts.after_response(response)) is None:
                    return _decode(call, response)
            _sleep(delay)

    def retrieve(self, text: str, *, k: int = 5, mode: str = "fused", dataset: str | None = None,
                 successors: int = 5) -> RetrieveResponse:
        return self._send(_Requests.retrieve(text, k, mode, dataset, successors))

    def retrieve_batch(self, queries: Sequence[RetrieveRequest | dict[str, Any]]) -> list[RetrieveResponse]:
        return self._send(_Requests.retrieve_batch(queries)).results

    def retrieve_start(self, task: str, *, k: int = 5, mode: str = "fused",
                       dataset: str | None = None, chains: bool = False) -> StartResponse:
        return self._send(_Requests.retrieve_start(task, k, mode, dataset, chains))

    def tasks(self, dataset: str, split: str, *, after: str | None = None, limit: int = 1000) -> TaskPage:
        """One page of GET /v1/tasks; pass the page's `next` as `after` for the next one."""
        return self._send(_Requests.tasks(dataset, split, after, limit))

    def plans(self, dataset: str, split: str, *, after: str | None = None, limit: int = 5000) -> PlanPage:
        """One page of GET /v1/plans (the tasks as plans); pass the page's `next` as `after`."""
        return self._send(_Requests.plans(dataset, split, after, limit))

    def event(self, uid: str, *, limit: int = 20) -> EventResponse:
        return self._send(_Requests.event(uid, limit))

    def task(self, uid: str) -> TaskResponse:
        return self._send(_Requests.task(uid))

    def concept_next(self, key: str, dataset: str, *, limit: int = 20) -> ConceptNextResponse:
        return self._send(_Requests.concept_next(key, dataset, limit))

    def stats(self) -> StatsResponse:
        return self._send(_Requests.stats())

    def health(self) -> Health:
        return self._send(_Requests.health())

    def ready(self) -> Readiness:
        return self._send(_Requests.ready())

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> KgApiClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class AsyncKgApiClient:
    """Async client; the same calls as KgApiClient, awaited."""

    def __init__(self, base_url: str | None = None, *, api_key: str | None = None, timeout: float = 10.0,
                 retry: RetryPolicy | None = None, transport: httpx.AsyncBaseTransport | None = None) -> None:
        self.retry = retry or RetryPolicy()
        self._http = httpx.AsyncClient(base_url=_base_url(base_url), headers=_headers(_api_key(api_key)),
                                       timeout=timeout, transport=transport)

    @property
    def base_url(self) -> str:
        return str(self._http.base_url).rstrip("/")

    async def _send(self, call: _Call[M]) -> M:
        attempts = _Attempts(self.retry, call)
        while True:
            try:
                response = await self._http.request(call.method, call.path, json=call.json,
                                                    params=call.params)
            except _RETRYABLE_ERRORS as exc:
                if (delay := attempts.after_error()) is None:
                    raise KgApiUnavailable(f"kg_api at {self._http.base_url} unreachable: {exc}") from exc
            else:
                if (delay := attempts.after_response(response)) is None:
                    return _decode(call, response)
            await _async_sleep(delay)

    async def retrieve(self, text: str, *, k: int = 5, mode: str = "fused", dataset: str | None = None,
                       successors: int = 5) -> RetrieveResponse:
        return await self._send(_Requests.retrieve(text, k, mode, dataset, successors))

    async def retrieve_batch(
        self, queries: Sequence[RetrieveRequest | dict[str, Any]]
    ) -> list[RetrieveResponse]:
        return (await self._send(_Requests.retrieve_batch(queries))).results

    async def retrieve_start(self, task: str, *, k: int = 5, mode: str = "fused",
                             dataset: str | None = None, chains: bool = False) -> StartResponse:
        return await self._send(_Requests.retrieve_start(task, k, mode, dataset, chains))

    async def tasks(self, dataset: str, split: str, *, after: str | None = None, limit: int = 1000) -> TaskPage:
        """One page of GET /v1/tasks; pass the page's `next` as `after` for the next one."""
        return await self._send(_Requests.tasks(dataset, split, after, limit))

    async def plans(self, dataset: str, split: str, *, after: str | None = None, limit: int = 5000) -> PlanPage:
        """One page of GET /v1/plans (the tasks as plans); pass the page's `next` as `after`."""
        return await self._send(_Requests.plans(dataset, split, after, limit))

    async def event(self, uid: str, *, limit: int = 20) -> EventResponse:
        return await self._send(_Requests.event(uid, limit))

    async def task(self, uid: str) -> TaskResponse:
        return await self._send(_Requests.task(uid))

    async def concept_next(self, key: str, dataset: str, *, limit: int = 20) -> ConceptNextResponse:
        return await self._send(_Requests.concept_next(key, dataset, limit))

    async def stats(self) -> StatsResponse:
        return await self._send(_Requests.stats())

    async def health(self) -> Health:
        return await self._send(_Requests.health())

    async def ready(self) -> Readiness:
        return await self._send(_Requests.ready())

    async def aclose(self) -> None:
        await self._http.aclose()

    async def __aenter__(self) -> AsyncKgApiClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()
