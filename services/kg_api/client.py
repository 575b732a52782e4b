"""Python clients of the knowledge service: `KgApiClient` (sync) and `AsyncKgApiClient`, typed with
the service's own response models.

Every call is a read, so it is retried, with exponential backoff, on 503 (honouring Retry-After, capped)
and on connection errors and timeouts; a 503 `overloaded` (the service's admission turning a request
away under load) is retried for up to `RetryPolicy.overload_wait_s` on top, so a batch job slows down
instead of failing when the machine is busy (the send loop and the policy are services.web.http_client's,
shared with the planner's client). Errors arrive as the domain errors of kg_schema.errors:
`KgApiBadInput` (a BadInput, 422), `KgApiNotFound` (a NotFound, 404), `KgApiUnavailable` (a
StoreUnavailable, 503 or unreachable after the retries), `KgApiError` for anything else.

    with KgApiClient("http://127.0.0.1:8100") as kg:
        hits = kg.retrieve("pick up the apple", k=5, mode="separate", dataset="alfred").hits
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any
from urllib.parse import quote

import httpx

from kg_schema.errors import BadInput, NotFound, StoreUnavailable
from services.kg_api.schemas import (
    BatchRetrieveResponse,
    ConceptEndsResponse,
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
from services.web.http_client import AsyncJsonClient, ErrorKinds, JsonClient, RetryPolicy, ServiceError
from services.web.http_client import Call as _Call

__all__ = ["DEFAULT_URL", "AsyncKgApiClient", "KgApiBadInput", "KgApiClient", "KgApiError", "KgApiNotFound",
           "KgApiUnauthorized", "KgApiUnavailable", "RetryPolicy"]

DEFAULT_URL = "http://127.0.0.1:8100"


class KgApiError(ServiceError):
    pass


class KgApiBadInput(KgApiError, BadInput):
    pass


class KgApiNotFound(KgApiError, NotFound):
    pass


class KgApiUnavailable(KgApiError, StoreUnavailable):
    pass


class KgApiUnauthorized(KgApiError):
    pass


ERRORS = ErrorKinds("kg_api", KgApiError, KgApiUnavailable,
                    {401: KgApiUnauthorized, 404: KgApiNotFound, 422: KgApiBadInput})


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
                 successors: int, ends: bool = False) -> _Call[RetrieveResponse]:
        body: dict[str, Any] = {"text": text, "k": k, "mode": mode, "successors": successors}
        if dataset is not None:
            body["dataset"] = dataset
        if ends:
            body["ends"] = True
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
    def concept_ends(key: str, dataset: str) -> _Call[ConceptEndsResponse]:
        return _Call("GET", f"/v1/concepts/{_quote(key)}/ends", ConceptEndsResponse, params={"dataset": dataset})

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


class KgApiClient(JsonClient):
    """Sync client. base_url defaults to EVENTKG_KG_API_URL, api_key to EVENTKG_API_KEY."""

    errors = ERRORS

    def __init__(self, base_url: str | None = None, *, api_key: str | None = None, timeout: float = 10.0,
                 retry: RetryPolicy | None = None, transport: httpx.BaseTransport | None = None) -> None:
        super().__init__(_base_url(base_url), headers=_headers(_api_key(api_key)), timeout=timeout, retry=retry,
                         transport=transport)

    def retrieve(self, text: str, *, k: int = 5, mode: str = "fused", dataset: str | None = None,
                 successors: int = 5, ends: bool = False) -> RetrieveResponse:
        return self._send(_Requests.retrieve(text, k, mode, dataset, successors, ends))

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

    def concept_ends(self, key: str, dataset: str) -> ConceptEndsResponse:
        return self._send(_Requests.concept_ends(key, dataset))

    def stats(self) -> StatsResponse:
        return self._send(_Requests.stats())

    def health(self) -> Health:
        return self._send(_Requests.health())

    def ready(self) -> Readiness:
        return self._send(_Requests.ready())



class AsyncKgApiClient(AsyncJsonClient):
    """Async client; the same calls as KgApiClient, awaited."""

    errors = ERRORS

    def __init__(self, base_url: str | None = None, *, api_key: str | None = None, timeout: float = 10.0,
                 retry: RetryPolicy | None = None, transport: httpx.AsyncBaseTransport | None = None) -> None:
        super().__init__(_base_url(base_url), headers=_headers(_api_key(api_key)), timeout=timeout, retry=retry,
                         transport=transport)

    async def retrieve(self, text: str, *, k: int = 5, mode: str = "fused", dataset: str | None = None,
                       successors: int = 5, ends: bool = False) -> RetrieveResponse:
        return await self._send(_Requests.retrieve(text, k, mode, dataset, successors, ends))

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

    async def concept_ends(self, key: str, dataset: str) -> ConceptEndsResponse:
        return await self._send(_Requests.concept_ends(key, dataset))

    async def stats(self) -> StatsResponse:
        return await self._send(_Requests.stats())

    async def health(self) -> Health:
        return await self._send(_Requests.health())

    async def ready(self) -> Readiness:
        return await self._send(_Requests.ready())
