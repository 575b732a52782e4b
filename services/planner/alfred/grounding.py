"""Grounding a coarse ALFRED goal in the task's structure: its type and the objects it names.

`ground(text)` reads the goal like ALFRED's `pddl_params`: the task type (one of the seven), the
object to move (`obj`), the final receptacle (`recep`), a movable receptacle carried with it
(`mrecep`), the lamp to switch on (`toggle`) and whether the object is sliced. Words come from the
vocabulary (train subgoal args + synonyms); a word naming several classes ("table", "lamp", "cup") is
resolved by `GroundingPriors` (how often that word meant each class in train goals, optionally in the
same scene) when given, else by the vocabulary's default.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import NamedTuple

from services.planner.alfred.vocabulary import (
    LAMPS,
    MOVABLE_RECEPTACLES,
    RECEPTACLES,
    Mention,
    Vocabulary,
    normalise,
)

PICK_PLACE = "pick_and_place_simple"
PICK_TWO = "pick_two_obj_and_place"
MOVABLE = "pick_and_place_with_movable_recep"
LOOK_AT = "look_at_obj_in_light"
HEAT = "pick_heat_then_place_in_recep"
COOL = "pick_cool_then_place_in_recep"
CLEAN = "pick_clean_then_place_in_recep"
TASK_TYPES = (PICK_PLACE, PICK_TWO, MOVABLE, LOOK_AT, HEAT, COOL, CLEAN)
# Types read from a word that names them; the others are read from what the goal does not say.
STATED_TYPES = frozenset({LOOK_AT, HEAT, COOL, CLEAN})

# The appliance each transformation uses: named in the goal, it is a tool, not the final receptacle.
APPLIANCE = {HEAT: "microwave", COOL: "fridge", CLEAN: "sinkbasin"}

_WORDS = {
    HEAT: r"heat|heats|heated|heating|warm|warmed|warming|warms|hot|cook|cooked|cooking|microwaved|"
          r"microwave (?:the|a|an)\b|nuke|nuked|bake|baked|toast|toasted",
    COOL: r"cool|cooled|cooling|cools|chill|chilled|chilling|chills|cold|refrigerate|refrigerated|"
          r"freeze|frozen|froze|frosty|icy|iced",
    CLEAN: r"clean|cleaned|cleaning|cleans|rinse|rinsed|rinsing|rinses|wash|washed|washing|washes|"
           r"wet|scrub|scrubbed|soak|soaked",
    LOOK_AT: r"look|looks|looking|examine|examines|examining|inspect|inspecting|inspects|study|"
             r"studying|view|viewing|read|reading|check|observe|observing|see|light|lit|turn on|"
             r"switch on|turned on|turning on",
    "sliced": r"slice|sliced|slices|slicing|cut|cuts|piece|pieces|chunk|chunks|wedge|wedges|chopped|"
              r"chop|half|halves|part",
    # Not "second" or "another" (an ordinal, an anaphor: 19 of 20 and 18 of 21 train-fit goals that
    # use one without another count word are not two-object tasks).
    "two": r"two|2|both|pair|couple|twice",
}
_PATTERNS = {k: re.compile(rf"\b(?:{v})\b") for k, v in _WORDS.items()}
_THROW_AWAY = re.compile(r"\b(?:throw|throws|threw|thrown|toss|tossed|discard|discarded|dispose|disposed|"
                         r"trash|trashed|garbage)\b")
_TRANSFORM_BY_APPLIANCE = {"microwave": HEAT, "fridge": COOL, "sinkbasin": CLEAN}
# "in/on the X" after the object: the receptacle slot is what follows a placement preposition.
_PLACEMENT = frozenset({"in", "on", "into", "onto", "inside", "to", "at", "under", "underneath", "within",
                        "upon", "atop", "beside", "next", "by", "near", "top", "towards", "toward"})
# A container with water is ALFRED's clean task (filled at the sink), whatever else the goal says: in
# train-fit 146 of the 149 goals that say so are clean tasks, "heat" or "cold" in them included.
_FILLED = re.compile(r"\b(?:fill|filled|fills|full of water|with water|water in it|of water|containing water|"
                     r"in water)\b")
# "clean up the forks": tidying, not washing (0 of 20 train-fit goals with it are clean tasks).
_TIDY = re.compile(r"\bclean up\b")
_SOURCE = frozenset({"from", "off", "out"})  # "the pillow from the sofa": where it was, not where it goes
# "to" that is part of a spatial phrase ("next to the sink", "in to the fridge"), not a destination.
_SPATIAL_TO = frozenset({"next", "close", "closest", "nearest", "in", "on", "up", "into", "onto", "right", "left"})
_ARTICLES = frozenset({"the", "a", "an"})
# Phrases that place the object by a receptacle rather than in or on it, by their kind.
_LANDMARKS = {("under",): "under", ("below",): "under", ("beneath",): "under", ("underneath",): "under",
              ("next", "to"): "beside", ("beside",): "beside", ("by",): "beside", ("near",): "beside",
              ("front", "of"): "beside", ("left", "of"): "beside", ("right", "of"): "beside",
              ("side", "of"): "beside", ("between",): "beside", ("close", "to"): "beside", ("behind",): "beside"}


@dataclass(frozen=True)
class TaskFrame:
    """What the goal asks for, in ALFRED's terms (lower-cased subgoal arg names)."""

    task_type: str
    obj: str | None = None
    recep: str | None = None
    mrecep: str | None = None
    toggle: str | None = None
    sliced: bool = False
    source: str | None = None  # where the goal says the object is ("the pillow from the sofa")
    knife: str | None = None   # a sliced goal's knife, when its similar train tasks say which (neighbours.py)
    # The receptacle was named as a landmark ("under the sink", "next to the microwave"): "under" or
    # "beside"; the plan model reads where such goals' objects went (`AlfredPlanModel.ground`).
    landmark: str | None = None


class PriorKey(NamedTuple):
    """One condition of a grounding prior: the mention's role in the plan (O, R, M, T; "" any), its
    words, its context (the task type for the object, else the object; None: any) and scene (None: any)."""

    role: str
    surface: str
    context: str | None = None
    scene: str | None = None


def prior_keys(role: str, surface: str, context: str, scene: str | None = None) -> list[PriorKey]:
    """The back-off chain, most specific first: role + context, role alone, the words alone; with a
    scene, the same three in that scene before them."""
    keys = [PriorKey(role, surface, context), PriorKey(role, surface), PriorKey("", surface)]
    return [k._replace(scene=scene) for k in keys] + keys if scene is not None else keys


class GroundingPriors:
    """How often an ambiguous word meant each class in train goals: PriorKey -> class -> count
    (`scene_counts` holds the keys with a scene)."""

    def __init__(self, counts: Mapping[PriorKey, Mapping[str, int]],
                 scene_counts: Mapping[PriorKey, Mapping[str, int]] | None = None) -> None:
        self.counts = counts
        self.scene_counts = scene_counts if scene_counts is not None else {}

    def choose(self, mention: Mention, scene: str | None = None, role: str = "", context: str = "") -> str:
        """The class `mention` most often meant: in this role with this context (the object, or for the
        object itself the task type) and scene when known, backing off to fewer conditions."""
        if len(mention.candidates) <= 1:
            return mention.name
        surface = mention.surface
        for key in prior_keys(role, surface, context, scene):
            counts = (self.counts if key.scene is None else self.scene_counts).get(key)
            if counts:
                best = max(mention.candidates, key=lambda c: (counts.get(c, 0), -mention.candidates.index(c)))
                if counts.get(best, 0) > 0:
                    return best
        return mention.name


def _has(kind: str, text: str) -> bool:
    return _PATTERNS[kind].search(text) is not None


def task_type_of(text: str, mentions: list[Mention]) -> tuple[str, bool]:
    """(task type, sliced) from the goal's words and the classes it names."""
    norm = normalise(text)
    words = norm.split()
    names = [m.name for m in mentions]
    sliced = _has("sliced", norm)
    lamp = any(set(m.candidates) & LAMPS for m in mentions)
    if _FILLED.search(norm):
        return CLEAN, sliced
    if _has(HEAT, norm):
        return HEAT, sliced
    if _has(COOL, norm):
        return COOL, sliced
    if _has(CLEAN, _TIDY.sub(" ", norm)):
        return CLEAN, sliced
    # "put the egg in the fridge, then in the microwave": an appliance that is not where the object
    # ends up (another receptacle follows it) is where it was transformed.
    for i, m in enumerate(mentions):
        kind = _TRANSFORM_BY_APPLIANCE.get(m.name)
        later = [n for n in mentions[i + 1:] if n.name in RECEPTACLES and n.name != m.name]
        if kind and later and not (m.start > 0 and words[m.start - 1] in _SOURCE):
            return kind, sliced
    if lamp and (_has(LOOK_AT, norm) or not any(n in RECEPTACLES for n in names)):
        return LOOK_AT, sliced
    carried = [m for m in mentions if m.name not in RECEPTACLES]
    # A container and something else carried is a movable-receptacle task, even when "both" are
    # moved: ALFRED's two-object tasks never put the objects into a carried container.
    containers = {m.name for m in carried if m.name in MOVABLE_RECEPTACLES}
    if containers and {m.name for m in carried} - containers:
        return MOVABLE, sliced
    repeated = len(carried) > len({m.name for m in carried})
    if _has("two", norm) or any(m.plural for m in carried[:1]) or repeated:
        return PICK_TWO, sliced
    return PICK_PLACE, sliced


def _follows(m: Mention, words: list[str], kinds: frozenset[str], reach: int) -> bool:
    """One of `kinds` is among the `reach` words before the mention ("from in the sink": reach 3)."""
    return any(m.start > j and words[m.start - 1 - j] in kinds for j in range(reach))


def _is_source(m: Mention, words: list[str]) -> bool:
    return _follows(m, words, _SOURCE, 3)


def _receptacle_after(mentions: list[Mention], words: list[str], exclude: set[str]) -> Mention | None:
    """The last receptacle mention; preferring one right after a placement preposition."""
    receptacles = [m for m in mentions if any(c in RECEPTACLES or c in MOVABLE_RECEPTACLES
                                              for c in m.candidates) and m.name not in exclude]
    # "the desk drawer", "the sink cabinet": a receptacle word right before another one modifies it.
    receptacles = [m for m in receptacles if not any(n.start == m.end for n in receptacles)]

    sources = [m for m in receptacles if _is_source(m, words)]
    placed = [m for m in receptacles if _follows(m, words, _PLACEMENT, 2) and m not in sources]
    if len(placed) > 1 and _destination(placed[-1], words):
        return placed[-1]  # "the book on the bed to the desk": the earlier one is where it lies
    pool = placed or [m for m in receptacles if m not in sources] or receptacles
    return pool[0] if placed else (pool[-1] if pool else None)


def _destination(m: Mention, words: list[str]) -> bool:
    """The mention follows a bare "to" ("to the desk"), not "next to", "close to" or "in to": where
    the object goes. Reading it so changes 40 train-fit goals' receptacle: 35 become right, none was
    (docs/experiments.md)."""
    j = m.start - 1
    if j >= 0 and words[j] in _ARTICLES:
        j -= 1
    return j >= 0 and words[j] == "to" and (j == 0 or words[j - 1] not in _SPATIAL_TO)


def landmark_kind(m: Mention, words: list[str]) -> str | None:
    """"under" / "beside" when the mention follows a landmark phrase ("under the sink"), else None."""
    end = m.start - 1 if m.start > 0 and words[m.start - 1] in _ARTICLES else m.start
    return next((_LANDMARKS[p] for p in (tuple(words[max(end - 2, 0):end]), tuple(words[max(end - 1, 0):end]))
                 if p in _LANDMARKS), None)


def ground(text: str, vocabulary: Vocabulary, priors: GroundingPriors | None = None,
           scene: str | None = None, hints: Mapping[str, float] | None = None,
           role_hints: Mapping[str, Mapping[str, float]] | None = None, task_type: str | None = None,
           mentions: list[Mention] | None = None) -> TaskFrame:
    """`hints`: weight per class from the goal's similar train tasks (`neighbours.word_hints`); a word
    naming several classes is read as the hinted one with the most weight, else by the priors.
    `role_hints`: the same per role the word plays here (O, R, M, T, S; `neighbours.role_hints`),
    asked first: the class the similar tasks used in that role. `task_type`: read the goal as this
    type (the similar tasks' unanimous one) instead of the one its words say. `mentions`: the text's
    `vocabulary.mentions`, when the caller has them already."""
    mentions = vocabulary.mentions(text) if mentions is None else mentions
    words = normalise(text).split()
    read_type, sliced = task_type_of(text, mentions)
    task_type = task_type or read_type

    def pick(m: Mention | None, role: str, context: str | None) -> str | None:
        if m is None:
            return None
        for weights in ((role_hints or {}).get(role), hints):
            hinted = [c for c in m.candidates if weights and weights.get(c, 0.0) > 0] if len(m.candidates) > 1 else []
            if hinted:
                return max(hinted, key=lambda c: (weights[c], -m.candidates.index(c)))  # type: ignore[index]
        return priors.choose(m, scene, role, context or "") if priors is not None else m.name

    if task_type == LOOK_AT:
        lamp = next((m for m in mentions if set(m.candidates) & LAMPS), None)
        obj = next((m for m in mentions if not set(m.candidates) & LAMPS and m.name not in RECEPTACLES), None)
        obj = obj or next((m for m in mentions if not set(m.candidates) & LAMPS), None)
        obj_name = pick(obj, "O", task_type)
        toggle = pick(lamp, "T", obj_name) if lamp is not None else None
        if toggle not in LAMPS:
            toggle = "desklamp"
        return TaskFrame(task_type, obj=obj_name, toggle=toggle, sliced=sliced,
                         source=_source(mentions, words, pick, obj_name))

    carried = [m for m in mentions if m.name not in RECEPTACLES]
    obj_m = carried[0] if carried else None
    frame = TaskFrame(task_type, obj=pick(obj_m, "O", task_type), sliced=sliced)
    rest = [m for m in mentions if m is not obj_m]
    if task_type == MOVABLE:
        # "put a box with keys in it on the couch": the container is the movable receptacle and the
        # other carried thing the object, whichever is named first.
        mrecep_m = next((m for m in carried if m.name in MOVABLE_RECEPTACLES), None)
        obj_m = next((m for m in carried if m is not mrecep_m and m.name != getattr(mrecep_m, "name", None)),
                     obj_m)
        rest = [m for m in mentions if m is not obj_m and m is not mrecep_m]
        obj_name = pick(obj_m, "O", task_type)
        frame = replace(frame, obj=obj_name, mrecep=pick(mrecep_m, "M", obj_name))
    exclude = {APPLIANCE[task_type]} if task_type in APPLIANCE else set()
    # The appliance of a transformation is never the final receptacle in ALFRED (0 of 8,729 train
    # heat/cool/clean plans): naming only it leaves the receptacle to the priors.
    recep_m = _receptacle_after(rest, words, exclude)
    recep = pick(recep_m, "R", frame.obj)
    if recep is None and _THROW_AWAY.search(" ".join(words)):
        recep = "garbagecan"
    return replace(frame, recep=recep, source=_source(mentions, words, pick, frame.obj),
                   landmark=landmark_kind(recep_m, words) if recep_m is not None else None)


def source_mention(mentions: list[Mention], words: list[str]) -> Mention | None:
    """The receptacle mention after "from"/"off"/"out of", if the goal names one."""
    for m in mentions:
        if _is_source(m, words) and any(c in RECEPTACLES for c in m.candidates):
            return m
    return None


def _source(mentions: list[Mention], words: list[str], pick: Callable[[Mention | None, str, str | None], str | None],
            obj: str | None) -> str | None:
    m = source_mention(mentions, words)
    return pick(m, "S", obj) if m is not None else None
