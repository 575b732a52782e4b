"""A scripted httpx transport and a record of the clients' sleeps, for the tests of the Python clients
(services.web.http_client and the clients built on it): each request takes the script's next answer,
or raises its next exception, and no retry sleeps for real."""

from __future__ import annotations

from collections.abc import Callable

import httpx
import pytest

from services.web import http_client

Script = list[httpx.Response | Exception]


def scripted(script: Script, seen: list[httpx.Request]) -> Callable[[httpx.Request], httpx.Response]:
    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request)
        step = script.pop(0)
        if isinstance(step, Exception):
            raise step
        return step
    return handler


def record_sleeps(monkeypatch: pytest.MonkeyPatch) -> list[float]:
    """The delays the send loops would sleep, in order, instead of sleeping them."""
    slept: list[float] = []

    async def fake_async_sleep(seconds: float) -> None:
        slept.append(seconds)

    monkeypatch.setattr(http_client, "_sleep", slept.append)
    monkeypatch.setattr(http_client, "_async_sleep", fake_async_sleep)
    return slept
