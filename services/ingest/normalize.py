"""Text normalisation (event deduplication) and concept keys (the conceptualised events).

`normalise_text`: lower case, punctuation removed, articles a/an/the dropped, spaces collapsed.

`concept_key(dataset, subtask)`:
- ALFRED: the structured subgoal, action + args joined by spaces ("PickupObject apple",
  "PutObject apple fridge", "GotoLocation countertop").
- R2R/REVERIE: "<verb> <landmark>" from the text, deterministic and explainable:
  1. the first word that is a known motion verb (inflections "walking", "passed" included) is mapped to
     its canonical verb by `CONCEPT_VERBS` (no verb found: "go");
  2. a particle right after it refines the verb: into/inside -> enter, out -> exit, past/by -> walk_past,
     up/down + stairs -> go_up/go_down; "make/take a left" -> turn left;
  3. the landmark is the head (last word) of the first noun phrase after the verb, skipping
     prepositions, adverbs and relational nouns ("in front of the sink" -> sink, "top of the stairs" ->
     stairs); rooms and areas keep their modifier ("living_room", "dining_area");
  4. turns and phrases without a landmark take their direction ("turn left", "go straight"); otherwise
     the verb alone ("stop").
"""

from __future__ import annotations

import string

from kg_schema.graph import Dataset
from kg_schema.records import Subtask

_ARTICLES = frozenset({"a", "an", "the"})
_APOSTROPHES = str.maketrans("", "", "'’`")
_PUNCTUATION = str.maketrans({c: " " for c in string.punctuation + "“”‘–—…"})


def normalise_text(text: str) -> str:
    """Lower case, apostrophes removed ("den's" -> "dens"), other punctuation -> space, no articles."""
    words = text.lower().translate(_APOSTROPHES).translate(_PUNCTUATION).split()
    return " ".join(w for w in words if w not in _ARTICLES)


# Canonical verb -> the surface verbs mapped to it (documented in docs/kg.md).
CONCEPT_VERBS: dict[str, tuple[str, ...]] = {
    "go": ("go", "walk", "head", "move", "proceed", "continue", "keep", "travel", "navigate", "step", "come",
           "get", "run", "jog", "cross", "follow", "approach", "take", "circle", "start", "begin"),
    "turn": ("turn", "veer", "bear", "rotate", "curve", "make", "hang", "face", "look"),
    "enter": ("enter",),
    "exit": ("exit", "leave"),
    "stop": ("stop", "wait", "stand", "halt", "pause", "remain", "stay"),
    "walk_past": ("pass",),
    "go_up": ("climb", "ascend"),
    "go_down": ("descend",),
}
_VERB_OF = {surface: canonical for canonical, surfaces in CONCEPT_VERBS.items() for surface in surfaces}
# Verbs that are also common landmark nouns ("the steps", "the head of the bed"): inside a noun phrase
# they are nouns, so they do not end it.
_NOUN_LIKE = frozenset({"step", "head", "face", "stand", "run", "circle", "set", "look", "start"})

# A particle after "go" that changes the event: "go into the kitchen" is entering it.
_PARTICLE_VERB = {"into": "enter", "inside": "enter", "in": "enter", "indoors": "enter", "out": "exit",
                  "outside": "exit", "outdoors": "exit", "past": "walk_past", "passed": "walk_past",
                  "by": "walk_past"}
_TURN_BY_NOUN = frozenset({"make", "take", "hang", "bear", "veer"})  # "make a left" is a turn
_STAIRS = frozenset({"stairs", "stair", "steps", "step", "staircase", "stairway", "stairwell", "staircases",
                     "ramp", "ladder", "flight"})
_TURN_DIRECTIONS = frozenset({"left", "right", "around", "back"})
_DIRECTIONS = _TURN_DIRECTIONS | {"straight", "forward", "ahead", "backwards"}
# Words that are never the landmark: prepositions, conjunctions, pronouns, adverbs, copulas.
_FUNCTION = frozenset({
    "to", "towards", "toward", "into", "in", "on", "at", "by", "of", "with", "past", "passed", "through",
    "near", "next", "until", "from", "around", "across", "along", "up", "down", "over", "under",
    "underneath", "beneath", "behind", "beside", "besides", "between", "before", "after", "onto", "inside",
    "outside", "indoors", "outdoors", "out", "off", "and", "then", "so", "while", "when", "once", "where",
    "which", "that", "who", "you", "your", "yourself", "it", "its", "them", "they", "this", "these",
    "those", "there", "here", "is", "are", "be", "being", "been", "will", "can", "should", "for", "if",
    "as", "or", "but", "slightly", "slight", "sharp", "hard", "immediately", "quick", "quickly", "all",
    "way", "just", "directly", "again", "further", "little", "bit", "few", "very", "away", "about",
    "alongside", "midway", "halfway", "close", "closer", "nearly", "almost", "right", "left", "straight",
    "forward", "ahead", "back", "backwards", "now", "still"
})
# Relational nouns name a part of the landmark ("the top of the stairs"): the landmark follows "of".
_RELATIONAL = frozenset({"front", "side", "end", "top", "bottom", "middle", "edge", "base", "foot", "head",
                         "center", "centre", "corner", "entrance", "back", "rest", "other", "far",
                         "opposite", "set", "flight", "pair", "row", "part", "area", "length"})
_NAMED_BY_MODIFIER = frozenset({"room", "area", "hall", "closet"})
# Modifiers that say which one, not what kind: "the next room" is a room, "the living room" a living_room.
_ORDINALS = frozenset({"first", "second", "third", "fourth", "next", "last", "another", "other", "same",
                       "immediate", "main", "small", "large", "big", "little", "open", "adjacent", "far"})


def _canonical_verb(word: str) -> str | None:
    """The canonical verb of a surface word, allowing -ing/-ed inflections (walking, passed, stopped)."""
    candidates = [word]
    for suffix in ("ing", "ed"):
        if word.endswith(suffix) and len(word) >= len(suffix) + 2:
            stem = word[: -len(suffix)]
            candidates += [stem, stem + "e", stem[:-1] if stem[-1] == stem[-2] else stem]
    return next((_VERB_OF[c] for c in candidates if c in _VERB_OF), None)


def _ends_phrase(word: str) -> bool:
    return word in _FUNCTION or (word in _VERB_OF and word not in _NOUN_LIKE)


def _landmark(words: list[str]) -> str | None:
    """Head word of the first noun phrase in `words` (see the module docstring, step 3)."""
    i = 0
    while i < len(words):
        while i < len(words) and (words[i] in _FUNCTION or _canonical_verb(words[i])):
            i += 1
        start = i
        while i < len(words) and not _ends_phrase(words[i]):
            i += 1
        phrase = words[start:i]
        if not phrase:
            return None
        if phrase[-1] in _RELATIONAL and i < len(words) and words[i] == "of":
            i += 1  # "the top of the stairs": the landmark is what follows "of"
            continue
        if phrase[-1] in _NAMED_BY_MODIFIER and len(phrase) > 1 and phrase[-2] not in _ORDINALS:
            return f"{phrase[-2]}_{phrase[-1]}"
        return phrase[-1]
    return None


def _vln_key(text: str) -> str:
    words = normalise_text(text).split()
    at = next((i for i, w in enumerate(words) if _canonical_verb(w)), None)
    if at is None:
        verb, surface, rest = "go", "", words
    else:
        verb, surface, rest = _canonical_verb(words[at]) or "go", words[at], words[at + 1:]
    # Adverbs may stand between a verb and its particle or direction ("walk straight into").
    lead = 0
    skippable = (_FUNCTION | _ORDINALS) - _PARTICLE_VERB.keys() - _TURN_DIRECTIONS - {"up", "down"}
    while lead < len(rest) and rest[lead] in skippable:
        lead += 1
    nxt = rest[lead] if lead < len(rest) else ""
    if surface in _TURN_BY_NOUN and nxt in ("left", "right"):
        verb = "turn"
    elif verb == "go" and nxt in _PARTICLE_VERB:
        verb = _PARTICLE_VERB[nxt]
    landmark = _landmark(rest)
    if verb == "go" and nxt in ("up", "down") and landmark in _STAIRS:
        verb = f"go_{nxt}"
    direction = next((w for w in rest[: lead + 2] if w in _DIRECTIONS), None)
    if verb == "turn" and direction:
        return f"turn {direction}"
    if landmark is None:
        return f"{verb} {direction}" if direction else verb
    return f"{verb} {landmark}"


def concept_key(dataset: Dataset | str, subtask: Subtask) -> str:
    """The concept an event is an instance of (see the module docstring)."""
    if Dataset(dataset) is Dataset.ALFRED and subtask.action:
        return " ".join((subtask.action, *(subtask.args or ())))
    return _vln_key(subtask.text)
