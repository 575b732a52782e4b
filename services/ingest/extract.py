"""Split R2R/REVERIE route paragraphs into sub-instructions (the fine subtasks of a route).

Two extractors share one interface, `split(paragraph) -> list[str]`:

- `RuleExtractor` (the default): offline, fast, explainable. It cuts a paragraph at
  1. sentence punctuation (. ! ? ;), always;
  2. a comma followed (after an optional "and"/"then") by a motion verb ("..., turn left");
  3. "and" / "and then" directly followed by a motion verb ("... and stop near the sink"),
  except where the clause before the cue cannot stand alone (rules 2 and 3 only):
  a. a bare turn with no landmark opening a sentence or following a comma ("turn left and walk to the
     door" is one step; after "and"/"then", "... and turn left | and walk ..." does cut),
  b. an opening clause of at most two words ("go inside and wait by the bed"),
  c. a subordinate opener that only sets the context of the next action
     ("once in, turn right", "at the top of the stairs, go left", "with the sofa on your left, ...").
  A lone "then" (without "and" or comma) does not cut: annotators split there about half of the time.
  The cues and their measured boundary rates are documented in docs/kg.md ("Subtask extraction").
- `LLMExtractor`: any OpenAI-compatible chat endpoint; answers are validated, cached on disk, and
  replaced by the rule split when invalid (counted in `stats`).

`split_punctuation` is the baseline (sentence punctuation and commas only).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from difflib import SequenceMatcher
from pathlib import Path
from typing import Protocol

import httpx
from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings

from kg_schema.errors import BadInput
from kg_schema.paths import CACHE_DIR
from kg_schema.settings import _config
from services.local_llm import LOCAL_LLM_URL, MODEL_ALIAS

# Verbs that start a navigation step; "and"/"then"/"," before one of these may open a new step.
MOTION_VERBS = frozenset({
    "walk", "go", "turn", "stop", "wait", "enter", "exit", "take", "make", "continue", "head", "pass",
    "keep", "leave", "move", "proceed", "follow", "step", "stand", "climb", "descend", "veer", "cross",
    "travel", "face", "pause", "approach", "bear", "circle", "curve", "ascend", "come", "hang", "stay",
    "remain", "navigate", "jog", "run", "pull", "rotate", "look"
})

_TOKEN = re.compile(r"[A-Za-z0-9']+|[.,!?;:]")
_SENTENCE_END = frozenset(".!?;")
_PUNCT = frozenset(".,!?;:")
_CONJ = frozenset({"and", "then"})
# A turn with no landmark: it only orients the action that follows it.
_BARE_TURN = re.compile(
    r"^(?:turn|veer|bear)(?: (?:to )?(?:your|the))?(?: (?:slightly|slight|sharp|hard|immediately|quick|a))?"
    r" ?(?:left|right|around)(?: again)?$")
# Openers that set the context of the next action instead of being a step of their own.
_SUBORDINATE = re.compile(r"^(?:and |then )*(?:once|after|when|as soon as|at the (?:top|bottom|end)|with)\b")


# The shared word tokenisation of the extraction metric and of answer validation.
_WORD = re.compile(r"[a-z0-9]+", re.I)


def word_spans(text: str) -> list[tuple[int, int]]:
    """Character spans of the words of `text` (ASCII alphanumeric runs)."""
    return [m.span() for m in _WORD.finditer(text)]


def words(text: str) -> list[str]:
    return [w.lower() for w in _WORD.findall(text)]


@dataclass(frozen=True)
class Piece:
    """One sub-instruction: its text and its character span in the paragraph."""

    text: str
    start: int
    end: int


@dataclass(frozen=True)
class _Token:
    text: str
    start: int
    end: int

    @property
    def low(self) -> str:
        return self.text.lower()


def _tokens(paragraph: str) -> list[_Token]:
    return [_Token(m.group(), m.start(), m.end()) for m in _TOKEN.finditer(paragraph)]


def _pieces(paragraph: str, tokens: list[_Token], cuts: Iterable[int]) -> list[Piece]:
    """Cut the token list before each index in `cuts`; drop punctuation at the piece edges."""
    bounds = [0, *sorted({c for c in cuts if 0 < c < len(tokens)}), len(tokens)]
    pieces = []
    for a, b in itertools.pairwise(bounds):
        words = [t for t in tokens[a:b] if t.text not in _PUNCT]
        if words:
            start, end = words[0].start, words[-1].end
            pieces.append(Piece(paragraph[start:end], start, end))
    return pieces


def _next_word_after_conj(tokens: list[_Token], j: int) -> str:
    while j < len(tokens) and tokens[j].low in _CONJ:
        j += 1
    return tokens[j].low if j < len(tokens) else ""


def _cues(tokens: list[_Token]) -> list[tuple[int, str]]:
    """Candidate cut points (token index where a new piece would start, cue kind)."""
    cues: list[tuple[int, str]] = []
    for i, tok in enumerate(tokens):
        if tok.text in _SENTENCE_END:
            cues.append((i + 1, "sentence"))
            continue
        joint = tok.text == "," or tok.low in _CONJ
        if not joint or _next_word_after_conj(tokens, i + 1) not in MOTION_VERBS:
            continue  # only a comma or a conjunction before a motion verb can open a step
        if tok.text == ",":
            cues.append((i + 1, "comma_verb"))
        # "and"/"then" right after a comma or another "and" belong to that earlier cue.
        elif i > 0 and tokens[i - 1].text != "," and tokens[i - 1].low != "and":
            cues.append((i, "and_verb" if tok.low == "and" else "then_verb"))
    return cues


def _clause_stands_alone(clause: list[_Token]) -> bool:
    words = [t.low for t in clause if t.text not in _PUNCT]
    if not words:
        return False
    text = " ".join(words)
    if _BARE_TURN.match(text) or _SUBORDINATE.match(text):
        return False
    return not (len(words) <= 2 and words[0] not in _CONJ)


def split_rules(paragraph: str) -> list[Piece]:
    """The rule-based split (see the module docstring for the rules)."""
    tokens = _tokens(paragraph)
    cuts, clause_start = [], 0
    for index, kind in _cues(tokens):
        # Sentences always cut; a lone "then" never does; other cues only after a self-contained clause.
        if kind == "sentence" or (kind != "then_verb" and _clause_stands_alone(tokens[clause_start:index])):
            cuts.append(index)
        clause_start = index
    return _pieces(paragraph, tokens, cuts)


def split_punctuation(paragraph: str) -> list[Piece]:
    """Baseline: cut after every sentence mark and comma."""
    tokens = _tokens(paragraph)
    marks = _SENTENCE_END | {","}
    return _pieces(paragraph, tokens, [i + 1 for i, t in enumerate(tokens) if t.text in marks])


class Extractor(Protocol):
    name: str

    def split(self, paragraph: str) -> list[str]: ...


class RuleExtractor:
    name = "rule"

    def split(self, paragraph: str) -> list[str]:
        return [p.text for p in split_rules(paragraph)]


class PunctuationExtractor:
    name = "punct"

    def split(self, paragraph: str) -> list[str]:
        return [p.text for p in split_punctuation(paragraph)]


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
