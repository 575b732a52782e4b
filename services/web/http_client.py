"""What the project's Python clients of its HTTP services share: a call, the retry policy, the error a
response maps to, and the sync and async send loops (`JsonClient`, `AsyncJsonClient`).
`services.kg_api.client` and `services.planner.client` are built on it; each names its own errors
(`ErrorKinds`) and its calls.

A call marked `retry` is retried, with exponential backoff, on 503 (honouring Retry-After, capped)
and on connection errors and timeouts; a 503 `overloaded` (a service's admission turning a request
away under load) is retried for up to `RetryPolicy.overload_wait_s` on top, so a batch job slows
down instead of failing when the machine is busy.
"""

from __future__ import annotations

import asyncio
import random
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Generic, Self, TypeVar

import httpx
from pydantic import BaseModel

from kg_schema.errors import EventKGError

M = TypeVar("M", bound=BaseModel)
RETRYABLE_ERRORS = (httpx.TransportError,)  # connect/read errors and timeouts


class ServiceError(EventKGError):
    """An answer of a service that is not the one asked for: its HTTP status, the envelope's code and
    the body (None when the service could not be reached)."""

    def __init__(self, message: str, status: int | None = None, code: str | None = None,
                 body: Any = None) -> None:
        super().__init__(message)
        self.status = status
        self.code = code
        self.body = body


@dataclass(frozen=True)
class ErrorKinds:
    """How one service's failures become its client's errors."""

    service: str                                   # the name in messages: "kg_api", "planner"
    base: type[ServiceError]                       # any other failure
    unavailable: type[ServiceError]                # unreachable, or 503 after the retries
    by_status: Mapping[int, type[ServiceError]]    # 404, 422, ...: the status's own error

    def of(self, response: httpx.Response) -> ServiceError:
        body, detail = _body(response)
        message = detail.get("message") or f"HTTP {response.status_code}"
        kind = self.unavailable if response.status_code == 503 else self.by_status.get(response.status_code, self.base)
        return kind(f"{response.request.method} {response.request.url.path}: {message}",
                    status=response.status_code, code=detail.get("code"), body=body)

    def unreachable(self, base_url: object, exc: Exception) -> ServiceError:
        return self.unavailable(f"{self.service} at {base_url} unreachable: {exc}")


def _body(response: httpx.Response) -> tuple[Any, dict[str, Any]]:
    """The response's body and its error envelope's `error` object ({} when it has none)."""
    try:
        body = response.json()
    except ValueError:
        return response.text, {}
    detail = body.get("error", {}) if isinstance(body, dict) else {}
    return body, detail if isinstance(detail, dict) else {}


@dataclass(frozen=True)
class RetryPolicy:
    retries: int = 3              # attempts after the first
    backoff_s: float = 0.25       # first delay; doubled each attempt, with jitter
    max_backoff_s: float = 5.0    # cap, also on the server's Retry-After
    # Total sleep a call may spend on 503 `overloaded` besides `retries`: back-pressure from the service's
    # admission, which says come back shortly. 0 for a service calling another on a caller's behalf, so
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
class Call(Generic[M]):
    """One request and the model its answer is read into."""

    method: str
    path: str
    model: type[M]
    json: Any = None
    params: dict[str, Any] = field(default_factory=dict)
    retry: bool = True
    ok_statuses: tuple[int, ...] = (200,)


class Attempts:
    """One call's retry state: after each failed try, the delay before the next one, or None to give up."""

    def __init__(self, policy: RetryPolicy, call: Call[Any]) -> None:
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
        if _body(response)[1].get("code") == "overloaded":
            # Jittered, so clients turned away together do not all come back in the same instant.
            wait = self.policy.delay(self.attempt, retry_after) * random.uniform(1.0, 1.5)
            if self.overload_waited + wait <= self.policy.overload_wait_s:
                self.overload_waited += wait
                return wait
        return self._next(retry_after)


def decode(call: Call[M], response: httpx.Response, errors: ErrorKinds) -> M:
    if response.status_code not in call.ok_statuses:
        raise errors.of(response)
    return call.model.model_validate_json(response.content)


def _sleep(seconds: float) -> None:
    time.sleep(seconds)


async def _async_sleep(seconds: float) -> None:
    # A module-level seam: tests replace this, not asyncio.sleep, which other threads' loops share.
    await asyncio.sleep(seconds)


class JsonClient:
    """A sync client of one service; a subclass sets `errors` and defines the calls."""

    errors: ClassVar[ErrorKinds]

    def __init__(self, base_url: str, *, headers: Mapping[str, str] | None = None, timeout: float = 10.0,
                 retry: RetryPolicy | None = None, transport: httpx.BaseTransport | None = None) -> None:
        self.retry = retry or RetryPolicy()
        self._http = httpx.Client(base_url=base_url, headers=dict(headers or {}), timeout=timeout,
                                  transport=transport)

    @property
    def base_url(self) -> str:
        return str(self._http.base_url).rstrip("/")

    def _send(self, call: Call[M]) -> M:
        attempts = Attempts(self.retry, call)
        while True:
            try:
                response = self._http.request(call.method, call.path, json=call.json, params=call.params)
            except RETRYABLE_ERRORS as exc:
                if (delay := attempts.after_error()) is None:
                    raise self.errors.unreachable(self._http.base_url, exc) from exc
            else:
                if (delay := attempts.after_response(response)) is None:
                    return decode(call, response, self.errors)
            _sleep(delay)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class AsyncJsonClient:
    """The async twin of JsonClient."""

    errors: ClassVar[ErrorKinds]

    def __init__(self, base_url: str, *, headers: Mapping[str, str] | None = None, timeout: float = 10.0,
                 retry: RetryPolicy | None = None, transport: httpx.AsyncBaseTransport | None = None) -> None:
        self.retry = retry or RetryPolicy()
        self._http = httpx.AsyncClient(base_url=base_url, headers=dict(headers or {}), timeout=timeout,
                                       transport=transport)

    @property
    def base_url(self) -> str:
        return str(self._http.base_url).rstrip("/")

    async def _send(self, call: Call[M]) -> M:
        attempts = Attempts(self.retry, call)
        while True:
            try:
                response = await self._http.request(call.method, call.path, json=call.json, params=call.params)
            except RETRYABLE_ERRORS as exc:
                if (delay := attempts.after_error()) is None:
                    raise self.errors.unreachable(self._http.base_url, exc) from exc
            else:
                if (delay := attempts.after_response(response)) is None:
                    return decode(call, response, self.errors)
            await _async_sleep(delay)

    async def aclose(self) -> None:
        await self._http.aclose()

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()
