"""One step of a subtask -> the network's inputs. The same code encodes training steps and the
agent's steps at run time, so the model sees at run time exactly what it was trained on.

Per step:
- text: the current subtask and the whole instruction (MiniLM vectors or word ids, `text.py`);
- around: the object names around the viewpoint (their mean vector, or their word ids);
- per candidate (at most `MAX_CANDIDATES`): the object names in its direction (likewise) and
  `GEOM` numbers: sin/cos of its relative heading, elevation, distance, visited, how many objects,
  the share of the subtask's / instruction's landmark words among its objects, whether it turns
  back, a slot kept at 0 (see `UNUSED_SLOT`), and the heuristic model's direction / elevation /
  landmark / next-landmark / leave agreements for this step (services.agent.heuristic_model), and
  whether its objects name the instruction's target object (head word; any word of its phrase) or
  its room (`target_words.py`: REVERIE's goal names the object after the verb, not at the end);
- history (the trajectory so far in this subtask): the object vectors of the last `HISTORY` chosen
  candidates, and numbers: dataset, step index (one-hot, capped), moves made in the episode, the
  last move's relative heading, and progress: moves made in the subtask over the moves it is
  expected to take (the heuristic's E, from the number of clauses); for STOP: whether the objects
  around name the subtask's goal phrase, its landmarks, the current clause's, and whether the
  subtask says to stop; whether the objects around name the instruction's target (head; phrase) or
  its room ("the target is visible here"), and the share of candidates already visited (exploration).
With graph features (a checkpoint trained with them, `Featurizer(graph=True)`), the step also reads
what the subtasks most similar to the current one ended near (`ends`: object class -> share, from
kg_api; services.agent.end_knowledge): per candidate, the share of its objects among them (in the
slot `UNUSED_SLOT` names), and one more number, the share of the objects around (`GRAPH_SCALARS`).
Object-name sets and texts are kept as ids into growing tables (`Featurizer.texts`, `.sets`) so that
a training set stores ints, not vectors.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from services.agent.environments.mp3d_graph import NavCandidate, NavObservation
from services.agent.heuristic_model import HeuristicActionModel, landmark_match, read_subtask
from services.agent.nav_model.target_words import read_target
from services.agent.nav_model.text import TextVectors, Vocabulary

MAX_CANDIDATES = 14          # the graphs' largest degree is 13
STOP = MAX_CANDIDATES        # the STOP slot of the outputs
HISTORY = 4
STEP_BINS = 8
GEOM = 21
DATASETS = ("r2r", "reverie")
SCALARS = len(DATASETS) + STEP_BINS + 14
GRAPH_SCALARS = 1            # with graph features: the expected end objects' share around
MAX_MOVES_SCALE = 15.0


@dataclass
class StepRow:
    """One encoded step: ids into the featurizer's tables plus numbers."""

    sub: int
    instr: int
    around: int
    cands: list[int]               # set ids, one per real candidate
    geom: np.ndarray               # [n, GEOM] float32
    hist: list[int]                # set ids of the last HISTORY chosen candidates (oldest first)
    scalars: np.ndarray            # [SCALARS] float32


@dataclass(frozen=True)
class Chosen:
    """What the history keeps of a chosen move: the objects in its direction and its relative heading."""

    objects: tuple[str, ...]
    heading: float


def chosen_of(candidate: NavCandidate) -> Chosen:
    return Chosen(candidate.objects, candidate.heading)


@dataclass(frozen=True)
class StepInput:
    """One step before encoding: what `Featurizer.step` reads. Kept raw where several models (an
    ensemble's members, each with its own vocabulary) must encode the same step."""

    observation: NavObservation
    subtask: str
    instruction: str
    history: tuple[Chosen, ...]
    dataset: str
    avoid: frozenset[int] = frozenset()
    ends: Mapping[str, float] | None = None   # the graph's expected end objects (graph features)


class StepRecorder:
    """A featurizer that encodes nothing: `step` returns the `StepInput` (for an ensemble's rows)."""

    def step(self, obs: NavObservation, subtask: str, instruction: str, history: Sequence[Chosen],
             dataset: str, avoid: frozenset[int] = frozenset(), ends: Mapping[str, float] | None = None
             ) -> StepInput:
        return StepInput(obs, subtask, instruction, tuple(history), dataset, avoid, ends)


def scalar_count(graph: bool) -> int:
    """Context numbers per step: SCALARS, and GRAPH_SCALARS more with graph features."""
    return SCALARS + (GRAPH_SCALARS if graph else 0)


def expected_score(names: Sequence[str], shares: Mapping[str, float]) -> float:
    """How much of what the similar subtasks ended near is among `names` (at most 1)."""
    return min(1.0, sum(shares.get(n, 0.0) for n in names))


# Was "this candidate is an avoided first move": training never passes `avoid`, so the checkpoints
# learnt nothing for it (its weights stayed at their initial values) and at run time it only moved
# the avoided slot's logit, which `choose` masks anyway, and with it the softmax that margins, STOP
# probabilities and `r_reading = "policy"` read. Kept at 0, as trained, so checkpoints stay readable;
# a checkpoint with graph features reads the candidate's expected-end share there.
UNUSED_SLOT = 0.0
UNUSED_INDEX = 10


class Featurizer:
    def __init__(self, vectors: TextVectors | Vocabulary, moves_per_clause: dict[str, float],
                 graph: bool = False) -> None:
        self.vectors = vectors
        self.graph = graph                 # read the graph's expected end objects (`ends`)
        self.n_scalars = scalar_count(graph)
        self.moves_per_clause = dict(moves_per_clause)
        self._heuristics = {d: HeuristicActionModel(m) for d, m in self.moves_per_clause.items()}
        self.texts: dict[str, int] = {}
        self.sets: dict[tuple[str, ...], int] = {(): 0}
        self._text_rows: list[np.ndarray] = []
        self._set_rows: list[np.ndarray] = [vectors.empty_set()]
        self._frozen: tuple[int, int, np.ndarray, np.ndarray] | None = None

    # --- tables ---

    def text_id(self, text: str) -> int:
        found = self.texts.get(text)
        if found is None:
            found = self.texts[text] = len(self._text_rows)
            self._text_rows.append(self.vectors.text_row(text))
        return found

    def set_id(self, names: Sequence[str]) -> int:
        key = tuple(sorted(set(names)))
        found = self.sets.get(key)
        if found is None:
            found = self.sets[key] = len(self._set_rows)
            self._set_rows.append(self.vectors.set_row(key))
        return found

    def tables(self) -> tuple[np.ndarray, np.ndarray]:
        """(text rows, set rows) as arrays (rebuilt only when a table grew): vectors, or word ids."""
        n_t, n_s = len(self._text_rows), len(self._set_rows)
        if self._frozen is None or self._frozen[:2] != (n_t, n_s):
            empty = self.vectors.empty_set()
            texts = np.stack(self._text_rows) if self._text_rows else np.zeros((0, *empty.shape), empty.dtype)
            self._frozen = (n_t, n_s, texts, np.stack(self._set_rows))
        return self._frozen[2], self._frozen[3]

    # --- one step ---

    def step(self, obs: NavObservation, subtask: str, instruction: str, history: Sequence[Chosen],
             dataset: str, ends: Mapping[str, float] | None = None) -> StepRow:
        """One step's row. `ends` is read only by a featurizer with graph features, which needs it
        (a model trained without them reads no graph)."""
        if dataset not in DATASETS:
            raise ValueError(f"dataset must be one of {DATASETS}, got {dataset!r}")
        if len(obs.candidates) > MAX_CANDIDATES:
            raise ValueError(f"{len(obs.candidates)} candidates; the model takes at most {MAX_CANDIDATES}")
        if self.graph and ends is None:
            raise ValueError("this model reads the graph's expected end objects: give the step's ends")
        n_step = len(history)
        reading = read_subtask(subtask)
        whole = read_subtask(instruction)
        target = read_target(instruction)
        heuristic = self._heuristics.get(dataset) or HeuristicActionModel()
        plan = heuristic._plan(reading, heuristic.expected_moves(reading))
        at = plan[min(n_step, len(plan) - 1)]
        k, cue, first = at
        clause = reading.clauses[k]
        nxt = reading.clauses[k + 1].landmarks if k + 1 < len(reading.clauses) else ()
        geom = np.zeros((len(obs.candidates), GEOM), dtype=np.float32)
        cands = []
        for i, c in enumerate(obs.candidates):
            d, e = heuristic._direction(c, cue, first)
            geom[i] = (
                math.sin(c.heading), math.cos(c.heading), math.sin(c.elevation), c.elevation,
                min(c.distance, 6.0) / 3.0, float(c.visited), min(len(c.objects), 20) / 10.0,
                landmark_match(reading.landmarks, c.objects), landmark_match(whole.landmarks, c.objects),
                float(abs(c.heading) > math.radians(135)), UNUSED_SLOT,
                d, e, landmark_match(clause.landmarks, c.objects), landmark_match(nxt, c.objects),
                landmark_match(clause.away, c.objects), float(cue is not None and cue.kind == "turn" and first),
                landmark_match(reading.goal, c.objects),
                landmark_match((target.head,), c.objects) if target.head else 0.0,
                landmark_match(target.phrase, c.objects), landmark_match(target.rooms, c.objects),
            )
            if self.graph:
                geom[i, UNUSED_INDEX] = expected_score(c.objects, ends or {})
            cands.append(self.set_id(c.objects))
        scalars = np.zeros(self.n_scalars, dtype=np.float32)
        scalars[DATASETS.index(dataset)] = 1.0
        scalars[len(DATASETS) + min(n_step, STEP_BINS - 1)] = 1.0
        base = len(DATASETS) + STEP_BINS
        scalars[base] = obs.moves / MAX_MOVES_SCALE
        expected = max(1, heuristic.expected_moves(reading))
        scalars[base + 4] = min(n_step / expected, 2.0)
        scalars[base + 5] = float(n_step >= expected)
        scalars[base + 6] = landmark_match(reading.goal, obs.around)
        scalars[base + 7] = landmark_match(reading.landmarks, obs.around)
        scalars[base + 8] = landmark_match(clause.landmarks, obs.around)
        scalars[base + 9] = float(reading.says_stop)
        scalars[base + 10] = landmark_match((target.head,), obs.around) if target.head else 0.0
        scalars[base + 11] = landmark_match(target.phrase, obs.around)
        scalars[base + 12] = landmark_match(target.rooms, obs.around)
        scalars[base + 13] = sum(c.visited for c in obs.candidates) / max(1, len(obs.candidates))
        if history:
            scalars[base + 1] = 1.0
            scalars[base + 2] = math.sin(history[-1].heading)
            scalars[base + 3] = math.cos(history[-1].heading)
        if self.graph:
            scalars[SCALARS] = expected_score(obs.around, ends or {})
        return StepRow(sub=self.text_id(subtask), instr=self.text_id(instruction), around=self.set_id(obs.around),
                       cands=cands, geom=geom, hist=[self.set_id(h.objects) for h in history[-HISTORY:]],
                       scalars=scalars)

    def encode(self, step: StepInput) -> StepRow:
        return self.step(step.observation, step.subtask, step.instruction, step.history, step.dataset,
                         step.ends if self.graph else None)


@dataclass
class Packed:
    """Many StepRows as padded arrays (ids, not vectors)."""

    sub: np.ndarray        # [N] int
    instr: np.ndarray      # [N]
    around: np.ndarray     # [N]
    cands: np.ndarray      # [N, C] set ids (0 = padding)
    mask: np.ndarray       # [N, C] bool: a real candidate
    geom: np.ndarray       # [N, C, GEOM] float16
    hist: np.ndarray       # [N, HISTORY] set ids (0 = none)
    scalars: np.ndarray    # [N, SCALARS (+ GRAPH_SCALARS)] float32

    def __len__(self) -> int:
        return int(self.sub.shape[0])


def pack(rows: Sequence[StepRow]) -> Packed:
    n = len(rows)
    out = Packed(sub=np.zeros(n, np.int64), instr=np.zeros(n, np.int64), around=np.zeros(n, np.int64),
                 cands=np.zeros((n, MAX_CANDIDATES), np.int64), mask=np.zeros((n, MAX_CANDIDATES), bool),
                 geom=np.zeros((n, MAX_CANDIDATES, GEOM), np.float16), hist=np.zeros((n, HISTORY), np.int64),
                 scalars=np.zeros((n, len(rows[0].scalars) if rows else SCALARS), np.float32))
    for i, r in enumerate(rows):
        out.sub[i], out.instr[i], out.around[i] = r.sub, r.instr, r.around
        m = len(r.cands)
        out.cands[i, :m] = r.cands
        out.mask[i, :m] = True
        out.geom[i, :m] = r.geom
        out.hist[i, :len(r.hist)] = r.hist
        out.scalars[i] = r.scalars
    return out
