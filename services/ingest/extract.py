"""R2R/REVERIE sub-instruction extraction for ingest: the rule extractor (kg_schema.instructions,
the default) or `LLMExtractor`, any OpenAI-compatible chat endpoint, whose answers are validated,
cached on disk, and replaced by the rule split when invalid (counted in `stats`).
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from difflib import SequenceMatcher
from pathlib import Path

import httpx
from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings

from kg_schema.errors import BadInput
from kg_schema.instructions import Extractor, PunctuationExtractor, RuleExtractor, words
from kg_schema.paths import CACHE_DIR
from kg_schema.settings import _config
from services.local_llm import LOCAL_LLM_URL, MODEL_ALIAS

# ---- LLM extractor -----------------------------------------------------------------------------

PROMPT_VERSION = "v1"
_SYSTEM_PROMPT = (
    "You split navigation instructions into their sub-instructions: the smallest steps an agent "
    "carries out one after another (e.g. 'exit the bedroom', 'turn left at the sofa', 'stop at the sink'). "
    "Copy the words of the instruction; do not add, reorder or paraphrase. "
    'Answer with a JSON list of strings only, e.g. ["exit the bedroom", "turn left at the sofa"].'
)
MIN_COVERAGE = 0.8  # word-sequence similarity between paragraph and joined answer (difflib ratio)


class LLMExtractConfig(BaseSettings):
    """OpenAI-compatible endpoint for `LLMExtractor` (EVENTKG_EXTRACT_LLM_* variables)."""

    model_config = _config()

    extract_llm_base_url: str = Field(default=LOCAL_LLM_URL,
                                      description="OpenAI-compatible base URL")
    extract_llm_model: str = Field(default=MODEL_ALIAS, description="chat model name")
    extract_llm_api_key: SecretStr | None = Field(default=None,
                                                  description="bearer token, if the endpoint needs one")
    extract_llm_timeout: float = Field(default=60.0, gt=0, description="seconds per request")


@dataclass
class LLMStats:
    calls: int = 0          # requests sent
    cache_hits: int = 0
    fallbacks: int = 0      # invalid answers replaced by the rule split
    errors: int = 0         # failed requests (not cached, so a later run retries them)
    invalid_reasons: dict[str, int] = field(default_factory=dict)


def parse_llm_answer(paragraph: str, content: str) -> list[str]:
    """The validated sub-instructions of an answer; ValueError says why an answer is unusable."""
    text = content.strip()
    fenced = re.match(r"^```(?:json)?\s*(.*?)\s*```$", text, re.S)
    if fenced:
        text = fenced.group(1)
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError("not JSON") from exc
    if not isinstance(value, list) or not value:
        raise ValueError("not a non-empty JSON list")
    if not all(isinstance(s, str) and s.strip() for s in value):
        raise ValueError("not a list of non-empty strings")
    pieces = [s.strip() for s in value]
    want, got = words(paragraph), words(" ".join(pieces))
    if SequenceMatcher(None, want, got, autojunk=False).ratio() < MIN_COVERAGE:
        raise ValueError("does not cover the paragraph")
    return pieces


class LLMExtractor:
    """Sub-instructions from a chat model, cached on disk per (model, prompt version, paragraph)."""

    name = "llm"

    def __init__(self, config: LLMExtractConfig | None = None, *, cache_dir: Path | None = None,
                 client: httpx.Client | None = None) -> None:
        self.config = config or LLMExtractConfig()
        self.cache_dir = cache_dir or CACHE_DIR / "extract"
        headers = {}
        if self.config.extract_llm_api_key is not None:
            headers["Authorization"] = f"Bearer {self.config.extract_llm_api_key.get_secret_value()}"
        self._client = client or httpx.Client(timeout=self.config.extract_llm_timeout)
        self._headers = headers
        self._fallback = RuleExtractor()
        self.stats = LLMStats()

    def close(self) -> None:
        self._client.close()

    def cache_key(self, paragraph: str) -> str:
        material = json.dumps([self.config.extract_llm_model, PROMPT_VERSION, paragraph])
        return hashlib.sha256(material.encode("utf-8")).hexdigest()

    def _cache_path(self, key: str) -> Path:
        return self.cache_dir / key[:2] / f"{key}.json"

    def _ask(self, paragraph: str) -> str | None:
        """The model's raw answer, from the cache when present; None when the request failed."""
        path = self._cache_path(self.cache_key(paragraph))
        if path.is_file():
            self.stats.cache_hits += 1
            return str(json.loads(path.read_text("utf-8"))["content"])
        self.stats.calls += 1
        body = {"model": self.config.extract_llm_model, "temperature": 0,
                "messages": [{"role": "system", "content": _SYSTEM_PROMPT},
                             {"role": "user", "content": paragraph}]}
        url = self.config.extract_llm_base_url.rstrip("/") + "/chat/completions"
        try:
            response = self._client.post(url, json=body, headers=self._headers)
            response.raise_for_status()
            content = response.json()["choices"][0]["message"]["content"]
        except (httpx.HTTPError, ValueError, KeyError, IndexError, TypeError):
            self.stats.errors += 1
            return None
        if not isinstance(content, str):
            content = json.dumps(content)
        path.parent.mkdir(parents=True, exist_ok=True)
        record = {"model": self.config.extract_llm_model, "prompt_version": PROMPT_VERSION,
                  "paragraph": paragraph, "content": content}
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(record), "utf-8")
        tmp.replace(path)  # atomic: a crash never leaves a half-written cache entry
        return content

    def split(self, paragraph: str) -> list[str]:
        content = self._ask(paragraph)
        if content is not None:
            try:
                return parse_llm_answer(paragraph, content)
            except ValueError as exc:
                reason = str(exc)
                self.stats.invalid_reasons[reason] = self.stats.invalid_reasons.get(reason, 0) + 1
        self.stats.fallbacks += 1
        return self._fallback.split(paragraph)


def make_extractor(name: str = "rule") -> Extractor:
    """An extractor by name: `rule` (default), `punct` (baseline) or `llm` (LLMExtractConfig settings)."""
    extractors: dict[str, Callable[[], Extractor]] = {
        "rule": RuleExtractor, "punct": PunctuationExtractor, "llm": LLMExtractor}
    if name not in extractors:
        raise BadInput(f"unknown extractor {name!r}; choose one of {sorted(extractors)}")
    return extractors[name]()
