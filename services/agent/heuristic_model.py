"""A heuristic action model: follows a sub-instruction's direction words and landmark names over the
text observations of the Matterport3D graph, and reports an S and R of its own. No learning, no
gold information: only the observation, the subtask text and its own steps.

Reading the subtask (cached per text)
- Clauses: the project's rule extractor (kg_schema.instructions) splits the subtask; a planned
  sub-instruction is usually one clause, a whole R2R instruction (base mode) three to four.
- Per clause, direction cues in text order: "turn around / go back / behind you" (180 deg),
  "slight(ly) left / veer left / bear left" (-45), "left" (-90), the same for right (+45, +90; not
  "right there", "right in front of", ...), "straight / forward / ahead / continue / down the hall"
  (0), "up the stairs / upstairs / climb" (up), "down the stairs / downstairs / descend" (down).
- Per clause, landmarks: the remaining content words (plural s stripped; verbs of REVERIE's
  object tasks such as "clean", "bring" are not landmarks); a room word also matches the objects
  typical of that room (`ROOM_OBJECTS`: kitchen -> sink, countertop, stove, ...), because the object
  annotations name objects, never rooms. Words after "exit / leave / out of" name what to move away from.
- The goal: the landmarks of the last clause that has any, the last word and the word before it when
  adjacent in the text ("coffee table").
- Expected moves E = max(1, ceil(moves_per_clause x clauses)), moves_per_clause the train split's
  mean path edges per extracted clause of the instruction followed.

Choosing a move (step i of the subtask, 0-based): the E expected moves are spread evenly over the
clauses, and a clause's moves over its cues; a turn cue applies to the first move of its share and
"keep going straight" (0 deg, relative to the direction just walked) to the rest; a stairs cue
prefers candidates above/below. Each candidate scores 0.55 x direction agreement ((1 + cos(delta)) / 2)
+ 0.3 x landmark match of the clause (share of its landmark groups named among the objects in that
direction) + 0.15 x that of the next clause + 0.1 x elevation agreement, minus 0.2 when it shows what
the clause says to leave, 0.5 when the agent has been there, and 1 for a move that already
failed from here (`avoid`).

S and R
- R: how well the recent moves match the subtask: the mean, over the last two moves, of
  q = 0.6 x direction agreement + 0.4 x landmark match of the chosen candidate, mapped to
  0.15 + 0.85 q (0.5 before any move). A move against the cue with nothing named in its direction
  gives R near 0.15, under the backtracking threshold x = 0.25.
- S = 1 when the goal is among the objects around and at least ceil(E / 2) moves were made, or when E
  moves were made; a subtask that is only "stop"/"wait" is done (and stops) without moving.
- STOP with S = 1 when the subtask says to stop, wait or stand; also when no candidate is left.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

from kg_schema.instructions import RuleExtractor
from services.agent.action_model import ActionChoice, StepRecord
from services.agent.environments.mp3d_graph import NavCandidate, NavObservation

ROOM_OBJECTS: dict[str, tuple[str, ...]] = {
    "kitchen": ("sink", "countertop", "counter", "stove", "oven", "refrigerator", "fridge", "microwave",
                "cabinet", "kitchen"),
    "bedroom": ("bed", "nightstand", "pillow", "dresser", "wardrobe", "headboard"),
    "bathroom": ("toilet", "bathtub", "towel", "washbasin", "shower", "sink", "mirror"),
    "restroom": ("toilet", "washbasin", "towel", "sink"),
    "toilet": ("toilet",),
    "living": ("couch", "sofa", "armchair", "tv", "fireplace", "coffee"),
    "lounge": ("couch", "sofa", "armchair", "tv", "fireplace"),
    "family": ("couch", "sofa", "armchair", "tv"),
    "dining": ("table", "chair", "chandelier"),
    "office": ("desk", "chair", "monitor", "computer", "bookshelf"),
    "study": ("desk", "bookshelf", "chair"),
    "laundry": ("washing", "dryer", "washer"),
    "closet": ("wardrobe", "clothes", "shelf"),
    "stair": ("stair", "railing", "banister", "rail"),
    "staircase": ("stair", "railing", "banister", "rail"),
    "steps": ("stair", "railing"),
    "hallway": ("picture", "door", "light"),
    "hall": ("picture", "door", "light"),
    "entryway": ("door", "mat", "coat"),
    "foyer": ("door", "mat", "coat"),
    "porch": ("chair", "railing", "plant"),
    "patio": ("chair", "table", "plant", "umbrella"),
    "garage": ("car", "shelf", "door"),
    "gym": ("treadmill", "exercise", "weight", "mirror"),
    "spa": ("bathtub", "towel", "massage"),
    "pool": ("pool", "chair", "umbrella"),
    "library": ("book", "bookshelf", "shelf"),
}

_STOP_WORDS_TEXT = (
    "a an the and then to of in on at into onto through past by near next with from until till up down "
    "your you walk go turn head continue keep move proceed take make stop wait stand enter exit leave "
    "pass follow step climb descend cross approach veer bear reach get straight forward ahead left right "
    "slight slightly around back behind there here it its that this which where when once after before "
    "toward towards room area side end front way all first second third other another again just little "
    "bit few feet steps long short towards past across between along inside outside out over under is are "
    "be will should see find yourself level floor clean wipe bring pick remove open close fold fix push pull "
    "switch empty fill water dust polish straighten adjust check touch sit lie look grab put place replace "
    "arrange tidy organize lift carry rinse wash unplug plug lower raise flip set bottom top middle "
    "near nearest closest far furthest one ones can could please"
)
_STOP_WORDS = frozenset(_STOP_WORDS_TEXT.split())
_WORD = re.compile(r"[a-z]+")
_STOP_CUE = re.compile(r"\b(?:stop|wait|halt|stand|remain|you are done|you have arrived)\b")
_ONLY_STOP = re.compile(r"^(?:(?:and|then)\s+)*(?:stop|wait|halt|stay|remain|stand still)\b"
                        r"(?:\s+(?:here|there|right there|now))?[\s.!]*$")

_CUES: list[tuple[re.Pattern[str], str, float]] = [  # (pattern, kind, heading in degrees)
    (re.compile(r"\b(?:turn around|turn back|go back|head back|walk back|behind you|u-?turn)\b"), "turn", 180.0),
    (re.compile(r"\b(?:slight(?:ly)?|veer|bear)\s+(?:to\s+)?(?:the\s+|your\s+)?left\b"), "turn", -45.0),
    (re.compile(r"\b(?:slight(?:ly)?|veer|bear)\s+(?:to\s+)?(?:the\s+|your\s+)?right\b"), "turn", 45.0),
    (re.compile(r"\bleft\b"), "turn", -90.0),
    (re.compile(r"\bright\b(?!\s+(?:there|here|in front|next|before|after|at|by|beside|outside|inside|"
                r"into|when|where|past|through|up|down|away))"), "turn", 90.0),
    (re.compile(r"\b(?:up\s+(?:the\s+)?(?:stairs|steps|staircase|stairway)|upstairs|climb|ascend)\b"), "up", 0.0),
    (re.compile(r"\b(?:down\s+(?:the\s+)?(?:stairs|steps|staircase|stairway)|downstairs|descend)\b"), "down", 0.0),
    (re.compile(r"\b(?:straight|forward|ahead|continue|down the (?:hall|hallway|corridor))\b"), "turn", 0.0),
]


@dataclass(frozen=True)
class Cue:
    kind: str        # "turn" (a heading relative to the agent's) | "up" | "down"
    heading: float   # radians, for "turn"


@dataclass(frozen=True)
class Clause:
    cues: tuple[Cue, ...]
    landmarks: tuple[frozenset[str], ...]   # groups: a word and, for rooms, its typical objects
    away: tuple[frozenset[str], ...]        # what "exit / leave / out of" says to move away from


@dataclass(frozen=True)
class Reading:
    """What the model reads from a subtask text."""

    clauses: tuple[Clause, ...]
    goal: tuple[frozenset[str], ...]
    says_stop: bool
    only_stop: bool

    @property
    def cues(self) -> tuple[Cue, ...]:
        return tuple(c for cl in self.clauses for c in cl.cues)

    @property
    def landmarks(self) -> tuple[frozenset[str], ...]:
        return tuple(g for cl in self.clauses for g in cl.landmarks)


_AWAY = re.compile(r"\b(?:exit|leave|out of|outside of)\s+(?:the\s+)?([a-z]+(?:\s+[a-z]+)?)")


def stem(word: str) -> str:
    """A plural folded by its ending ("towels" -> towel, "bodies" -> body): how landmark words compare."""
    if len(word) > 3 and word.endswith("ies"):
        return word[:-3] + "y"
    if len(word) > 3 and word.endswith("s") and not word.endswith("ss"):
        return word[:-1]
    return word


def landmark_group(raw: str) -> frozenset[str]:
    """The word (stemmed) and, for a room word, the objects typical of that room."""
    word = stem(raw)
    return frozenset({word, *ROOM_OBJECTS.get(word, ()), *ROOM_OBJECTS.get(raw, ())})


def _cues(low: str) -> tuple[Cue, ...]:
    found: list[tuple[int, Cue]] = []
    taken: list[tuple[int, int]] = []
    for pattern, kind, degrees in _CUES:
        for m in pattern.finditer(low):
            if any(a < m.end() and m.start() < b for a, b in taken):
                continue  # part of an earlier, more specific cue ("slightly left" is not also "left")
            taken.append(m.span())
            found.append((m.start(), Cue(kind, math.radians(degrees))))
    return tuple(c for _, c in sorted(found, key=lambda x: x[0]))


def _content(low: str) -> list[tuple[int, str]]:
    """(token position, word) of the landmark words of a text."""
    out = []
    for pos, raw in enumerate(_WORD.findall(low)):
        if raw in _STOP_WORDS or stem(raw) in _STOP_WORDS or len(raw) < 3:
            continue
        out.append((pos, raw))
    return out


def _clause(text: str) -> tuple[Clause, list[tuple[int, str]]]:
    low = text.lower()
    away_words = {w for m in _AWAY.finditer(low) for w in m.group(1).split() if w not in _STOP_WORDS}
    content = _content(low)
    groups, seen = [], set()
    for _, raw in content:
        if raw in away_words or stem(raw) in seen:
            continue
        seen.add(stem(raw))
        groups.append(landmark_group(raw))
    away = tuple(landmark_group(w) for w in sorted(away_words))
    return Clause(_cues(low), tuple(groups), away), [(p, w) for p, w in content if w not in away_words]


@lru_cache(maxsize=50_000)
def read_subtask(text: str) -> Reading:
    low = text.lower()
    pieces = [p for p in RuleExtractor().split(text) if p.strip()] or [text]
    clauses: list[Clause] = []
    goal: tuple[frozenset[str], ...] = ()
    for piece in pieces:
        clause, content = _clause(piece)
        clauses.append(clause)
        if content:
            (p_last, w_last), before = content[-1], content[-2] if len(content) > 1 else None
            words = [w_last] if before is None or before[0] != p_last - 1 else [before[1], w_last]
            goal = tuple(landmark_group(w) for w in words)
    return Reading(tuple(clauses), goal, bool(_STOP_CUE.search(low)), bool(_ONLY_STOP.match(low.strip())))


def _object_words(names: Sequence[str]) -> frozenset[str]:
    return frozenset(stem(w) for name in names for w in _WORD.findall(name.lower()))


def landmark_match(groups: Sequence[frozenset[str]], names: Sequence[str]) -> float:
    """Share of landmark groups with a word among the object names (0 when the subtask names none)."""
    if not groups:
        return 0.0
    words = _object_words(names)
    return sum(1 for g in groups if g & words) / len(groups)


def _agreement(delta: float) -> float:
    return (1.0 + math.cos(delta)) / 2.0


class HeuristicActionModel:
    """See the module docstring. `moves_per_clause` is the train split's mean path edges per extracted
    clause of the instruction the agent follows."""

    name = "heuristic"

    def __init__(self, moves_per_clause: float = 1.4) -> None:
        if moves_per_clause <= 0:
            raise ValueError(f"moves_per_clause must be > 0, got {moves_per_clause}")
        self.moves_per_clause = moves_per_clause

    def expected_moves(self, reading: Reading) -> int:
        return max(1, math.ceil(self.moves_per_clause * len(reading.clauses) - 1e-9))

    @staticmethod
    def _plan(reading: Reading, expected: int) -> list[tuple[int, Cue | None, bool]]:
        """Per expected move: (clause index, the cue governing it, first move of that cue's share)."""
        n = len(reading.clauses)
        shares = [min(n - 1, s * n // expected) for s in range(expected)]
        plan: list[tuple[int, Cue | None, bool]] = []
        for s, k in enumerate(shares):
            local = s - shares.index(k)
            size = shares.count(k)
            cues = reading.clauses[k].cues
            if not cues:
                plan.append((k, None, local == 0))
                continue
            j = min(len(cues) - 1, local * len(cues) // size)
            first = local == 0 or j != min(len(cues) - 1, (local - 1) * len(cues) // size)
            plan.append((k, cues[j], first))
        return plan

    @staticmethod
    def _direction(c: NavCandidate, cue: Cue | None, first: bool) -> tuple[float, float]:
        """(direction agreement, elevation agreement) of a candidate."""
        target = cue.heading if cue is not None and cue.kind == "turn" and first else 0.0
        d = _agreement(c.heading - target)
        if cue is not None and cue.kind == "up":
            e = 1.0 if c.elevation > 0.1 else 0.0
        elif cue is not None and cue.kind == "down":
            e = 1.0 if c.elevation < -0.1 else 0.0
        else:
            e = 1.0 - min(1.0, abs(c.elevation) / 0.5)
        return d, e

    def act(self, observation: NavObservation, subtask: str, instruction: str,
            history: Sequence[StepRecord], avoid: frozenset[int] = frozenset()) -> ActionChoice:
        reading = read_subtask(subtask)
        step = len(history)
        if reading.only_stop:
            return ActionChoice(None, 1, 1.0, stop=True)
        expected = self.expected_moves(reading)
        plan = self._plan(reading, expected)
        arrived = bool(reading.goal) and all(landmark_match((g,), observation.around) for g in reading.goal)
        if (step > 0 and arrived and step >= math.ceil(expected / 2)) or step >= expected:
            return ActionChoice(None, 1, self._r(reading, plan, history, None), stop=reading.says_stop)
        if not observation.candidates:
            return ActionChoice(None, 1, 0.0, stop=True)
        best, best_score, best_q = None, -math.inf, 0.0
        for c in observation.candidates:
            score, q = self._score(c, reading, plan[step])
            if c.index in avoid:
                score -= 1.0
            if score > best_score:
                best, best_score, best_q = c, score, q
        assert best is not None
        return ActionChoice(best.index, 0, self._r(reading, plan, history, best_q))

    @staticmethod
    def _score(c: NavCandidate, reading: Reading, at: tuple[int, Cue | None, bool]) -> tuple[float, float]:
        """(choice score, step quality q) of moving to candidate `c` (see the module docstring)."""
        k, cue, first = at
        clause = reading.clauses[k]
        d, e = HeuristicActionModel._direction(c, cue, first)
        o = landmark_match(clause.landmarks, c.objects)
        ahead = landmark_match(reading.clauses[k + 1].landmarks, c.objects) if k + 1 < len(reading.clauses) else 0.0
        away = landmark_match(clause.away, c.objects)
        score = 0.55 * d + 0.3 * o + 0.15 * ahead + 0.1 * e - 0.2 * away - (0.5 if c.visited else 0.0)
        return score, 0.6 * d + 0.4 * max(o, ahead)

    def _r(self, reading: Reading, plan: list[tuple[int, Cue | None, bool]], history: Sequence[StepRecord],
           quality: float | None) -> float:
        """R = 0.15 + 0.85 x the mean quality of the last two moves (this one, when moving, included)."""
        qs = []
        for j, h in enumerate(history):
            if h.choice.move is not None and h.choice.move < len(h.observation.candidates) and j < len(plan):
                qs.append(self._score(h.observation.candidates[h.choice.move], reading, plan[j])[1])
        if quality is not None:
            qs.append(quality)
        qs = qs[-2:]
        if not qs:
            return 0.5
        return max(0.0, min(1.0, 0.15 + 0.85 * sum(qs) / len(qs)))
