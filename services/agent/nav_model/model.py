"""`LearnedActionModel`: the trained network as the agent's `ActionModel` (services.agent.action_model).

Per call it encodes the step (features.py), runs the network once, and answers:
- the argmax over the candidates + STOP (an avoided move is never chosen);
- STOP means "the subtask is done where I stand": `ActionChoice(None, s=1, r)`; the planner then
  gives the next subtask (in base mode, none: the episode ends there);
- a move reports S = 1 when sigmoid(S logit) of the chosen candidate is >= `s_threshold` (0.5), and
  R = sigmoid(R logit) of the chosen candidate;
- every choice reports its margin (top-1 minus top-2 probability over the allowed candidates + STOP),
  which the `least-sure` retry reads, and STOP's probability where STOP was allowed, which the
  `best-stop` rewind reads.
With no candidate at all it stops the episode (S = 1, R = 0).

`EnsembleActionModel`: several checkpoints (other seeds) run on the same step; their action
probabilities are averaged before the same choice (`eval nav --model a.pt,b.pt,c.pt`), S and R
averaged too unless `ensemble_s` / `ensemble_r` ask for another combination (`combine_members`).
Both answer `outputs_many` (many steps at once, as `eval calibration` reads them) and `outputs`
(one step, as the agent asks), so the calibration reads exactly what the agent acts on.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from services.agent.action_model import ActionChoice, StepRecord
from services.agent.end_knowledge import EndKnowledge, toward_expected_ends
from services.agent.environments.mp3d_graph import NavObservation
from services.agent.heuristic_model import landmark_match
from services.agent.nav_model.checkpoint import Checkpoint, CheckpointError, first_line, load_checkpoint
from services.agent.nav_model.features import STOP, Featurizer, StepInput, chosen_of, pack
from services.agent.nav_model.target_words import read_target
from services.agent.nav_model.text import DEFAULT_CACHE, TextVectors, Vocabulary

BATCH = 1024   # steps per forward pass in `outputs_many`
Outputs = tuple[np.ndarray, np.ndarray, np.ndarray]   # (action probabilities, S, R), each [N, slots]


class _ChoosesFromOutputs:
    """`act` from `outputs_many` (action probabilities, S, R per slot): shared by one model and an ensemble."""

    s_threshold: float
    dataset: str
    done_needs_target: bool = False    # S = 1 and STOP only with the instruction's target in view (REVERIE)
    r_reading: str = "head"            # what a choice reports as R (R_READINGS)
    end_knowledge: EndKnowledge | None = None  # the graph's expected end objects per subtask (planS/planF)
    end_weight: float = 0.0            # their weight on each move and STOP (`toward_expected_ends`)

    @property
    def reads_graph(self) -> bool:
        """Whether the network takes the graph's expected end objects as inputs (graph features)."""
        raise NotImplementedError

    def outputs_many(self, steps: Sequence[StepInput]) -> Outputs:
        raise NotImplementedError

    def outputs(self, observation: NavObservation, subtask: str, instruction: str,
                history: Sequence[StepRecord], avoid: frozenset[int] = frozenset()
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(action probabilities, S, R) per slot (candidates, then STOP at index STOP) for one step."""
        chosen = tuple(chosen_of(h.observation.candidates[h.choice.move]) for h in history
                       if h.choice.move is not None and h.choice.move < len(h.observation.candidates))
        ends = self.end_knowledge(subtask) if self.reads_graph and self.end_knowledge is not None else None
        probs, s, r = self.outputs_many([StepInput(observation, subtask, instruction, chosen, self.dataset, avoid,
                                                   ends)])
        return probs[0], s[0], r[0]

    def act(self, observation: NavObservation, subtask: str, instruction: str,
            history: Sequence[StepRecord], avoid: frozenset[int] = frozenset()) -> ActionChoice:
        if not observation.candidates:
            return ActionChoice(None, 1, 0.0, stop=True)
        probs, s, r = self.outputs(observation, subtask, instruction, history, avoid)
        if self.end_knowledge is not None and self.end_weight > 0:
            probs = toward_expected_ends(probs, observation, self.end_knowledge(subtask), self.end_weight)
        if self.done_needs_target:
            probs, s = done_only_at_target(probs, s, observation, instruction)
        return choose(probs, s, r, observation, history, avoid, self.s_threshold, self.r_reading)


def done_only_at_target(probs: np.ndarray, s: np.ndarray, observation: NavObservation,
                        instruction: str) -> tuple[np.ndarray, np.ndarray]:
    """REVERIE's success is standing where the target is seen, so the agent may end its goal only
    there: STOP only when the objects around name the instruction's target (its head word, read by
    `target_words.read_target`), S = 1 on a move only toward objects naming it; elsewhere it keeps
    searching until the move budget. Instructions without a readable target are left as they are."""
    head = read_target(instruction).head
    if not head:
        return probs, s
    probs, s = probs.copy(), s.copy()
    if landmark_match((head,), observation.around) == 0:
        probs[STOP] = -1.0
    for c in observation.candidates:
        if landmark_match((head,), c.objects) == 0:
            s[c.index] = 0.0
    return probs, s


class LearnedActionModel(_ChoosesFromOutputs):
    name = "learned"

    def __init__(self, checkpoint: Checkpoint, dataset: str, vectors: TextVectors | None = None,
                 s_threshold: float = 0.5) -> None:
        """`vectors` replaces the MiniLM vectors of a "vectors" checkpoint (tests); a learned
        vocabulary comes from the checkpoint itself."""
        import torch

        from services.agent.nav_model.network import NavNet

        torch.set_num_threads(1)
        self.checkpoint = checkpoint
        self.dataset = dataset
        self.s_threshold = s_threshold
        self.vectors: TextVectors | Vocabulary
        if checkpoint.text_kind == "tokens":
            self.vectors = Vocabulary(checkpoint.vocab)
        else:
            self.vectors = vectors if vectors is not None else TextVectors(checkpoint.embedding_model,
                                                                           cache_dir=DEFAULT_CACHE)
        if self.vectors.dim != checkpoint.text_dim:
            raise CheckpointError(f"the checkpoint was trained on {checkpoint.text_dim}-dimensional embeddings "
                                  f"({checkpoint.embedding_model}); {self.vectors.model} gives {self.vectors.dim}")
        self.featurizer = Featurizer(self.vectors, checkpoint.moves_per_clause, graph=checkpoint.graph_features)
        self.net = NavNet(checkpoint.text_dim, checkpoint.hidden, checkpoint.text_kind, graph=checkpoint.graph_features)
        try:
            self.net.load_state_dict(checkpoint.state_dict)
        except RuntimeError as exc:
            raise CheckpointError(f"the checkpoint's weights do not fit this network ({first_line(exc)})") from exc
        self.net.eval()

    @property
    def reads_graph(self) -> bool:
        return self.checkpoint.graph_features

    @classmethod
    def load(cls, path: Path, dataset: str, vectors: TextVectors | None = None) -> LearnedActionModel:
        ckpt = load_checkpoint(path, expect_dim=vectors.dim if vectors is not None else None)
        try:
            return cls(ckpt, dataset, vectors)
        except CheckpointError as exc:
            raise CheckpointError(f"{path}: {exc}") from exc

    def warm(self, texts: Sequence[str]) -> None:
        """Embed many texts at once (faster than one by one on first use)."""
        self.vectors.ensure(texts)

    def outputs_many(self, steps: Sequence[StepInput]) -> Outputs:
        """(action probabilities, S, R) per step and slot (candidates, then STOP at index STOP)."""
        from services.agent.nav_model.network import outputs

        packed = pack([self.featurizer.encode(step) for step in steps])
        return outputs(self.net, packed, np.arange(len(packed)), *self.featurizer.tables(), batch=BATCH)


# What a choice reports as R for the backtracking rule: the R head at the chosen slot (the paper's),
# the policy's own probability of the chosen move ("policy"), or one less the policy's probability
# of going back where it just came from ("back": read at the decision after a move, it judges that
# move). On the agent's own first moves the R head, trained on expert against random moves, barely
# tells a wrong turn from a right one (docs/experiments.md).
R_READINGS = ("head", "policy", "back")


def choose(probs: np.ndarray, s: np.ndarray, r: np.ndarray, observation: NavObservation,
           history: Sequence[StepRecord], avoid: frozenset[int], s_threshold: float,
           r_reading: str = "head") -> ActionChoice:
    """The argmax over candidates + STOP (never an avoided move), with S and R at it (R as
    `r_reading` says). A slot without a candidate is never chosen. When every move is avoided and
    STOP is ruled out too (`done_only_at_target` in a dead end the retry must leave by its only
    exit), the avoided move is allowed again: it is the only way to go on searching."""
    if r_reading not in R_READINGS:
        raise ValueError(f"r_reading must be one of {', '.join(R_READINGS)}, got {r_reading!r}")
    probs = probs.copy()
    probs[len(observation.candidates):STOP] = -np.inf
    allowed = probs.copy()
    for i in avoid:
        if 0 <= i < len(observation.candidates):
            allowed[i] = -1.0
    if allowed.max() < 0:
        allowed = probs
    best = int(np.argmax(allowed))
    if r_reading == "back":
        back = observation.back
        r_value = 1.0 - float(max(0.0, probs[back])) if back is not None else 1.0
    else:
        r_value = float(min(1.0, max(0.0, (r if r_reading == "head" else probs)[best])))
    margin = decision_margin(allowed, best)
    stop_p = float(min(1.0, probs[STOP])) if probs[STOP] >= 0 else None   # < 0: ruled out (the target gate)
    if best == STOP:
        return ActionChoice(None, 1, r_value, margin=margin, stop_p=stop_p)
    return ActionChoice(best, int(s[best] >= s_threshold), r_value, margin=margin, stop_p=stop_p)


def decision_margin(allowed: np.ndarray, best: int) -> float:
    """Top-1 minus top-2 probability over the options the choice could take (the negative entries
    are the ruled-out ones); with a single option, its probability."""
    options = allowed[allowed >= 0]
    rest = np.delete(allowed, best)
    second = float(rest[rest >= 0].max()) if len(options) > 1 else 0.0
    return float(min(1.0, max(0.0, float(allowed[best]) - second)))


class EnsembleActionModel(_ChoosesFromOutputs):
    """The mean of several learned models' outputs (seeds of one recipe), then the same choice."""

    name = "learned-ensemble"

    def __init__(self, members: Sequence[LearnedActionModel], s_threshold: float = 0.5,
                 r_combine: str = "mean", s_combine: str = "mean") -> None:
        if not members:
            raise CheckpointError("an ensemble needs at least one checkpoint")
        for what, how in (("R", r_combine), ("S", s_combine)):
            if how not in COMBINES:
                raise ValueError(f"{what} combine must be one of {', '.join(COMBINES)}, got {how!r}")
        self.members = list(members)
        self.dataset = self.members[0].dataset
        self.s_threshold = s_threshold
        self.r_combine = r_combine
        self.s_combine = s_combine

    @classmethod
    def load(cls, paths: Sequence[Path], dataset: str, r_combine: str = "mean",
             s_combine: str = "mean") -> EnsembleActionModel:
        return cls([LearnedActionModel.load(Path(p), dataset) for p in paths],
                   r_combine=r_combine, s_combine=s_combine)

    @property
    def reads_graph(self) -> bool:
        return any(m.reads_graph for m in self.members)

    def warm(self, texts: Sequence[str]) -> None:
        for m in self.members:
            m.warm(texts)

    def outputs_many(self, steps: Sequence[StepInput]) -> Outputs:
        """The members' mean action probabilities, and their S and R combined by `s_combine` /
        `r_combine` (each member encodes the steps with its own vocabulary): the one place an
        ensemble's outputs are combined."""
        each = [m.outputs_many(steps) for m in self.members]
        member_probs = np.stack([e[0] for e in each])
        agreement = (member_agreement(member_probs, [step.avoid for step in steps])
                     if "mean-agree" in (self.s_combine, self.r_combine) else None)
        s = combine_members(np.stack([e[1] for e in each]), self.s_combine, agreement)
        r = combine_members(np.stack([e[2] for e in each]), self.r_combine, agreement)
        return member_probs.mean(axis=0), s, r


# How an ensemble combines its members' S or R per step and slot. The mean of three R heads pulls
# an off-course R up (docs/experiments.md), so the backtracking rule may read a
# pessimistic one instead: the lowest member, the median (a majority vote for S at 0.5), the mean
# less one standard deviation across members (low where their R disagree), or the mean times the
# share of members whose own choice is that slot (low where their actions disagree).
_REDUCE: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "mean": lambda v: v.mean(axis=0), "min": lambda v: v.min(axis=0), "median": lambda v: np.median(v, axis=0),
    "max": lambda v: v.max(axis=0), "mean-std": lambda v: v.mean(axis=0) - v.std(axis=0)}
COMBINES = (*_REDUCE, "mean-agree")


def member_agreement(member_probs: np.ndarray, avoid: Sequence[frozenset[int]]) -> np.ndarray:
    """member_probs [members, N, slots] -> [N, slots]: the share of members whose argmax (never an
    avoided move, as in `choose`) is each slot."""
    masked = member_probs.copy()
    for n, moves in enumerate(avoid):
        for i in moves:
            if 0 <= i < masked.shape[2] and i != STOP:
                masked[:, n, i] = -1.0
    best = masked.argmax(axis=2)                                    # [members, N]
    slots = np.arange(masked.shape[2])
    return (best[:, :, None] == slots[None, None, :]).mean(axis=0)


def combine_members(values: np.ndarray, how: str, agreement: np.ndarray | None = None) -> np.ndarray:
    """values [members, N, slots] -> [N, slots], clipped to [0, 1] (`agreement` for mean-agree)."""
    if how == "mean-agree":
        if agreement is None:
            raise ValueError("mean-agree needs the members' agreement")
        out = values.mean(axis=0) * agreement
    elif how in _REDUCE:
        out = _REDUCE[how](values)
    else:
        raise ValueError(f"combine must be one of {', '.join(COMBINES)}, got {how!r}")
    return np.clip(out, 0.0, 1.0)
