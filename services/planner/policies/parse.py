"""Reading and checking an LLM's answer: the fixed line format of `prompt`, tolerant of chat noise
(markdown, numbering, quotes, a preamble), strict about the subgoal itself."""

from __future__ import annotations

import re
from collections.abc import Collection
from dataclasses import dataclass

from kg_schema.records import Subtask
from services.planner.alfred.templates import ARITY, describe

_SUBGOAL = re.compile(
    r"(?:subgoal\s*:\s*)?\b([A-Za-z]+Object|GotoLocation)\s*\(\s*([^)]*)\)\s*(?:\|\s*(.*))?", re.IGNORECASE)
_SUBTASK = re.compile(r"subtask\s*:\s*(.+)", re.IGNORECASE)
_DONE = re.compile(r"^\W*done\W*$", re.IGNORECASE)
_ACTIONS = {a.lower(): a for a in ARITY}


class Unusable(ValueError):
    """The answer cannot be used; the message says why (it is fed back to the LLM once)."""


@dataclass(frozen=True)
class Parsed:
    step: Subtask | None  # None: DONE


def _lines(answer: str) -> list[str]:
    return [ln.strip().strip("`*>#-").strip() for ln in answer.splitlines() if ln.strip().strip("`*")]


def parse_alfred(answer: str, vocabulary: Collection[str] | None = None) -> Parsed:
    lines = _lines(answer)
    if not lines:
        raise Unusable("the answer was empty")
    for line in lines:
        m = _SUBGOAL.search(line)
        if m is None:
            continue
        action = _ACTIONS.get(m.group(1).lower())
        if action is None:
            raise Unusable(f"unknown action {m.group(1)!r}; use one of {', '.join(ARITY)}")
        raw = [a.strip().strip("'\"") for a in m.group(2).split(",")]
        args = tuple(a.lower().replace(" ", "") for a in raw if a)
        if len(args) != ARITY[action]:
            raise Unusable(f"{action} takes {ARITY[action]} argument(s), got {len(args)}")
        if vocabulary is not None:
            unknown = [a for a in args if a not in vocabulary]
            if unknown:
                raise Unusable(f"unknown object name(s) {', '.join(unknown)}; use ALFRED names such as "
                               "countertop, fridge, apple")
        text = (m.group(3) or "").strip().strip("\"'") or describe(action, args)
        return Parsed(Subtask(text, action, args))
    if any(_DONE.match(line) for line in lines):
        return Parsed(None)
    raise Unusable("no line in the form 'SUBGOAL: Action(arg) | words' or DONE")


def parse_vln(answer: str) -> Parsed:
    lines = _lines(answer)
    for line in lines:
        m = _SUBTASK.search(line)
        if m is not None and m.group(1).strip().strip("\"'"):
            return Parsed(Subtask(m.group(1).strip().strip("\"'")))
    if any(_DONE.match(line) for line in lines):
        return Parsed(None)
    raise Unusable("no line in the form 'SUBTASK: words' or DONE")
