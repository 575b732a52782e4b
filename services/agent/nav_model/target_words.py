"""What object an instruction asks for, read by rule, for the model's match features.

REVERIE's coarse goals say where to go, then what to do with which object ("Go to the laundry room
and open the cabinet above the washing machine"): the target is the first noun phrase after the
action's verb, not the last words (the heuristic's goal phrase, `read_subtask(...).goal`, names
the target in 23% of REVERIE train goals; this rule's head word in 68%, any word of its phrase in
78%, measured on the train hold-out, see docs/navigation.md). R2R routes end in "... and stop at
the X": the same rule reads the last clause.

- The action part: the text after the last " and " (REVERIE's "go to ... and <action>"; "wipe and
  clean the mirror" keeps its object), else the whole text.
- Its first noun phrase: the words after a determiner within its first four words (else after the
  verb) up to a preposition, relative word or punctuation, leading modifiers ("first", "small")
  skipped, "the stack of X" read as X; the head is its last word ("the two person chair" -> chair).
- The room: room words of the text (the heuristic's `ROOM_OBJECTS` keys, which also match the
  objects typical of the room).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache

from services.agent.heuristic_model import ROOM_OBJECTS, landmark_group, stem

_TOKEN = re.compile(r"[a-z]+|[,.;!?]")
_DETERMINERS_TEXT = "the a an my your that those these this all some both each every"
_DETERMINERS = frozenset(_DETERMINERS_TEXT.split())
_PHRASE_END_TEXT = (
    "on in at of to from by near next with that which who whose where closest nearest above below under "
    "behind beside besides between inside into onto off over across against along around beneath "
    "underneath for and or so then while is are was it s you closer farthest furthest left right")
_PHRASE_END = frozenset(_PHRASE_END_TEXT.split())
# Words that open a phrase but are not the object ("the stack of clothes", "the top of the sink").
_CONTAINERS_TEXT = "stack pile photo top bottom side end front back set pair bunch couple row"
_CONTAINERS = frozenset(_CONTAINERS_TEXT.split())
_MODIFIERS_TEXT = ("lowest highest first second third fourth last top bottom middle small large big little "
                   "hanging sitting standing located")
_MODIFIERS = frozenset(_MODIFIERS_TEXT.split())


@dataclass(frozen=True)
class TargetReading:
    head: frozenset[str]                  # the target's head word (stemmed) as a landmark group
    phrase: tuple[frozenset[str], ...]    # every word of the target's noun phrase
    rooms: tuple[frozenset[str], ...]     # room words and their typical objects


def _phrase_at(tokens: list[str], start: int) -> tuple[list[str], int]:
    words: list[str] = []
    i = start
    while i < len(tokens):
        t = tokens[i]
        if not t.isalpha() or t in _PHRASE_END:
            if words:
                break
        elif t not in _DETERMINERS and not (not words and t in _MODIFIERS):
            words.append(t)
        i += 1
    return words, i


def _first_phrase(tokens: list[str]) -> list[str]:
    # The verb's object opens within a few words ("bring me the towel"), else it has no determiner.
    start = next((i + 1 for i, t in enumerate(tokens[:4]) if t in _DETERMINERS), 1 if len(tokens) > 1 else 0)
    words, end = _phrase_at(tokens, start)
    if words and words[-1] in _CONTAINERS and end < len(tokens) and tokens[end] == "of":
        inner, _ = _phrase_at(tokens, end + 1)
        if inner:
            return inner
    return words


@lru_cache(maxsize=50_000)
def read_target(text: str) -> TargetReading:
    low = text.lower()
    _, sep, action = low.rpartition(" and ")
    tokens = _TOKEN.findall(action if sep and action.strip() else low)
    phrase = _first_phrase(tokens)
    head = frozenset({stem(phrase[-1])}) if phrase else frozenset()
    rooms = tuple(landmark_group(w) for w in dict.fromkeys(stem(t) for t in _TOKEN.findall(low)) if w in ROOM_OBJECTS)
    return TargetReading(head, tuple(frozenset({stem(w)}) for w in phrase), rooms)
