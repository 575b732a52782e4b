"""How a route paragraph (R2R, REVERIE) splits into sub-instructions: the rule the graph's R2R and
REVERIE events were made with, so every layer that decomposes an instruction (ingest, the planner,
the agent's action model, the extraction evaluation) splits it the same way.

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
- `split_punctuation` is the baseline (sentence punctuation and commas only).
The LLM extractor (services.ingest.extract) has the same `Extractor` interface.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Protocol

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


_SENTENCE_BREAK = re.compile(r"(?<=[.!?])\s+")
COARSE_MIN_WORDS = 4


def coarse_goal(instruction: str) -> str:
    """The goal part of a fine-grained route instruction (R2R's `--instruction coarse`): its last
    sentence, or its last two when the last has fewer than COARSE_MIN_WORDS words ("Stop.", "Wait
    there."). An instruction of one sentence is its own goal."""
    sentences = [s.strip() for s in _SENTENCE_BREAK.split(" ".join(instruction.split())) if s.strip()]
    if not sentences:
        return instruction
    goal = sentences[-1]
    if len(goal.split()) < COARSE_MIN_WORDS and len(sentences) > 1:
        goal = f"{sentences[-2]} {goal}"
    return goal
