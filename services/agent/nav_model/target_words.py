"""What object an instruction asks for, read by rule, for the model's match features.

REVERIE's coarse goals say where to go, then what to do with which object ("Go to the laundry room
and open the cabinet above the washing machine"): the target is the first noun phrase after the
action's verb, not the last words (the heuristic's goal phrase, `read_subtask(...).goal`, names
the target in 23% of REVERIE train goals). Over the 10,312 REVERIE train goals whose target is
annotated at the goal, this reader's head word group names the target in 76.0% (the v3 reader, the
first noun phrase and its last word only: 66.7%; `scripts/target_reader_accuracy.py`, see
docs/experiments.md). R2R routes end in "... and stop at the X": the same rule reads the
last clause.

- The action part: the last clause split at " and " (REVERIE's "go to ... and <action>"; "wipe and
  clean the mirror" keeps its object), else the whole text; when its object is a pronoun ("and
  bring it to me") the clause before it.
- Its object phrase: the words after a determiner within its first four words (else after the
  verb) up to a preposition, relative word, participle or adverb ("the towel hanging on ...", "the
  table completely onto ..."), punctuation or another determiner, leading modifiers ("first",
  "small") skipped, "the stack of X" read as X; place phrases ("the bathroom", "level 2") passed
  over while the clause goes on; a vague head ("the items on the shelf", "one of the cushions")
  replaced by the next phrase.
- The head group: the last word, the names the boxes use for it ("painting" -> picture, "tv" <->
  television), a compound's joined form ("counter top" -> countertop); for a part ("the lid of the
  toilet", "the cabinet doors") also the word before it and the next phrase's head.
- The room: room words of the text (the heuristic's `ROOM_OBJECTS` keys, which also match the
  objects typical of the room).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache

from services.agent.heuristic_model import ROOM_OBJECTS, landmark_group, stem

_TOKEN = re.compile(r"[a-z]+|[,.;!?]")
_DETERMINERS_TEXT = "the a an my your that those these this all some both each every any"
_DETERMINERS = frozenset(_DETERMINERS_TEXT.split())
_PHRASE_END_TEXT = (
    "on in at of to from by near next with that which who whose where closest nearest above below under "
    "behind beside besides between inside into onto off over across against along around beneath "
    "underneath for and or so then while is are was it s you closer farthest furthest left right "
    # what follows a noun without being part of it: participles, adverbs, particles, clause words
    "hanging sitting standing located placed mounted lying resting leaning positioned hung grouped stacked "
    "displayed situated kept stored attached directly exactly just completely carefully gently neatly "
    "properly out away down up opposite toward towards "
    "facing if whether there here what whats when until before after as")
_PHRASE_END = frozenset(_PHRASE_END_TEXT.split())
# Words that open a phrase but are not the object ("the stack of clothes", "the top of the sink").
_CONTAINERS_TEXT = "stack pile photo top bottom side end front back set pair bunch couple row roll"
_CONTAINERS = frozenset(_CONTAINERS_TEXT.split())
# (A participle before the noun, "the hanging towel", is skipped as a leading phrase end.)
_MODIFIERS_TEXT = ("lowest highest first second third fourth last top bottom middle small large big little "
                   "two three four five six")
_MODIFIERS = frozenset(_MODIFIERS_TEXT.split())
# An action part whose object is one of these names it elsewhere: "... and bring it to me".
_PRONOUNS_TEXT = "me us him her them it this everything anything something nothing"
_PRONOUNS = frozenset(_PRONOUNS_TEXT.split())
# Heads that say "some object" and leave the annotated one to the next phrase ("the items on the
# shelf" is a shelf in REVERIE's boxes; "one of the cushions"; "the water in the sink"; "what is
# in the cabinet" needs no entry: "what" ends a phrase, so the reader passes over it).
_VAGUE_TEXT = "item object thing stuff one water content brightness reflection yourself"
_VAGUE = frozenset(_VAGUE_TEXT.split())
# Parts of an object that the boxes annotate as the object ("the lid of the toilet", "the cabinet
# doors", "the bulb in the lamp"): the head also matches the word before it and the next phrase's head.
_PARTS_TEXT = "bulb lightbulb lid rim frame door handle knob seat shade top"
_PARTS = frozenset(_PARTS_TEXT.split())
# Place phrases passed over while the clause goes on ("Go to the bathroom ... clean the cabinets").
_PLACES_TEXT = "room hallway hall level floor stair staircase landing area corner house home balcony deck lounge"
_PLACES = frozenset({*ROOM_OBJECTS, *_PLACES_TEXT.split()})
# Names the boxes use for what instructions call otherwise (both ways; stemmed).
_SYNONYM_PAIRS = ("tv television", "picture painting", "picture photo", "picture portrait", "chair armchair",
                  "pillow cushion", "lamp light", "couch sofa", "trashcan trash", "plant flowerpot",
                  "plant pot", "faucet sink", "tap sink", "countertop counter", "lightswitch switch",
                  "rug carpet", "fireplace fire", "shelve shelf", "bulb light", "bulb lamp", "lightbulb lamp")
_SYNONYMS: dict[str, set[str]] = {}
for _pair in _SYNONYM_PAIRS:
    _a, _b = _pair.split()
    _SYNONYMS.setdefault(_a, set()).add(_b)
    _SYNONYMS.setdefault(_b, set()).add(_a)


@dataclass(frozen=True)
class TargetReading:
    head: frozenset[str]                  # the target's head word (stemmed) as a landmark group
    phrase: tuple[frozenset[str], ...]    # every word of the target's noun phrase
    rooms: tuple[frozenset[str], ...]     # room words and their typical objects


def _phrase_at(tokens: list[str], start: int) -> tuple[list[str], int]:
    """The noun phrase from `start` (leading ends, determiners and modifiers skipped) and where it ended."""
    words: list[str] = []
    i = start
    while i < len(tokens):
        t = tokens[i]
        if not t.isalpha() or t in _PHRASE_END or (words and t in _DETERMINERS):
            if words:
                break
        elif t not in _DETERMINERS and not (not words and t in _MODIFIERS):
            words.append(t)
        i += 1
    return words, i


def _first_phrase(tokens: list[str]) -> tuple[list[str], int]:
    # The verb's object opens within a few words ("bring me the towel"), else it has no determiner.
    start = next((i + 1 for i, t in enumerate(tokens[:4]) if t in _DETERMINERS), 1 if len(tokens) > 1 else 0)
    words, end = _phrase_at(tokens, start)
    if words and words[-1] in _CONTAINERS and end < len(tokens) and tokens[end] == "of":
        inner, inner_end = _phrase_at(tokens, end + 1)
        if inner:
            return inner, inner_end
    return words, end


def _object_phrase(tokens: list[str]) -> tuple[list[str], list[str]]:
    """The clause's object phrase past place phrases, and the phrase after it (for vague heads and parts)."""
    words, end = _first_phrase(tokens)
    while words and stem(words[-1]) in _PLACES and end < len(tokens):
        later, later_end = _phrase_at(tokens, end)
        if not later:
            break
        words, end = later, later_end
    after, after_end = _phrase_at(tokens, end)
    if words and stem(words[-1]) in _VAGUE and after:
        words, (after, _) = after, _phrase_at(tokens, after_end)
    return words, after


def _head_group(words: list[str], after: list[str]) -> frozenset[str]:
    head = stem(words[-1])
    group = {head, *_SYNONYMS.get(head, ())}
    if len(words) > 1:
        group.add(stem(words[-2] + words[-1]))         # "counter top" -> countertop, "trash can" -> trashcan
    if head in _PARTS:
        if len(words) > 1:
            group.add(stem(words[-2]))                 # "the cabinet doors"
        if after:
            group.add(stem(after[-1]))                 # "the lid of the toilet"
    return frozenset(group)


@lru_cache(maxsize=50_000)
def read_target(text: str) -> TargetReading:
    low = text.lower()
    clauses = [c for c in low.split(" and ") if c.strip()] or [low]
    words: list[str] = []
    after: list[str] = []
    named = False
    # The last clause's object, unless it is a pronoun ("and bring it to me"): then the clause before.
    for clause in reversed(clauses):
        words, after = _object_phrase(_TOKEN.findall(clause))
        named = bool(words) and not set(words) <= _PRONOUNS
        if named:
            break
    head = _head_group(words, after) if named else frozenset()
    rooms = tuple(landmark_group(w) for w in dict.fromkeys(stem(t) for t in _TOKEN.findall(low)) if w in ROOM_OBJECTS)
    return TargetReading(head, tuple(frozenset({stem(w)}) for w in words), rooms)
