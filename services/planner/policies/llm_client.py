"""A small OpenAI-compatible chat client (OpenAI, vLLM, Ollama, llama.cpp server) over httpx."""

from __future__ import annotations

import asyncio
from typing import Any

import httpx

from kg_schema.errors import EventKGError


class LlmUnavailable(EventKGError):
    """The chat endpoint did not answer usefully after the retries."""


class ChatClient:
    def __init__(self, base_url: str, model: str, api_key: str | None = None, timeout: float = 30.0,
                 retries: int = 2, max_tokens: int = 64,
                 transport: httpx.AsyncBaseTransport | None = None) -> None:
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self._http = httpx.AsyncClient(base_url=base_url.rstrip("/"), headers=headers, timeout=timeout,
                                       transport=transport)
        self.model = model
        self.retries = retries
        self.max_tokens = max_tokens

    async def chat(self, messages: list[dict[str, str]]) -> str:
        body: dict[str, Any] = {"model": self.model, "messages": messages, "temperature": 0,
                                "max_tokens": self.max_tokens}
        last_error = ""
        for attempt in range(self.retries + 1):
            try:
                response = await self._http.post("/chat/completions", json=body)
            except httpx.TransportError as exc:
                last_error = f"{type(exc).__name__}: {exc}"
            else:
                # 429 and 5xx are worth another try; other statuses will not change on retry.
                if response.status_code == 200:
                    return _content(response)
                last_error = f"HTTP {response.status_code}: {response.text[:200]}"
                if response.status_code != 429 and response.status_code < 500:
                    break
            if attempt < self.retries:
                await asyncio.sleep(min(0.2 * 2 ** attempt, 2.0))
        raise LlmUnavailable(f"chat endpoint {self._http.base_url} failed: {last_error}")

    async def aclose(self) -> None:
        await self._http.aclose()


def _content(response: httpx.Response) -> str:
    try:
        content = response.json()["choices"][0]["message"]["content"]
    except (ValueError, KeyError, IndexError, TypeError) as exc:
        raise LlmUnavailable(f"chat endpoint answered without choices[0].message.content: {exc}") from exc
    return content if isinstance(content, str) else ""
