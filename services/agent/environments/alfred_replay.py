"""ALFRED subgoal replay: episodes judged against expert subgoal sequences, without a simulator.

This is not AI2-THOR. The world state is only "how many of the task's gold subgoals (the expert's
`high_pddl`, NoOp excluded) are done, in order". The small model is simulated from the paper's R
training labels, so the environment exercises the planner + backtracking loop on real tasks and
real expert path lengths, and nothing about perception or low-level control.
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from kg_schema.graph import Dataset
from kg_schema.records import NOOP, Subtask, TaskRecord, normalise_subgoal
from services.agent.backtracking import r_labels
from services.agent.environments.base import ActionSignal, Environment, Observation, Settled, SubtaskOutcome
from services.agent.metrics import alfred_episode
from services.agent.plan import PlanStep

ENVIRONMENT_NAME = "alfred-subgoal-replay (expert subgoals, not the AI2-THOR simulator)"
GC_DEFINITION = ("fraction of gold subgoals completed in order; ALFRED's GC counts PDDL goal "
                 "conditions checked in the simulator, which this replay cannot")


STRICT_DEFINITION = ("every gold subgoal done and every executed subtask (backtracked ones included) "
                     "was the next gold subgoal when it ran")


@dataclass(frozen=True)
class SignalNoise:
    """Noise on the simulated small model: each S reading flips with probability `s_flip`; each R
    reading gets Gaussian noise of std `r_std`, clipped to [0, 1]."""

    s_flip: float = 0.0
    r_std: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.s_flip <= 1.0 or self.r_std < 0.0:
            raise ValueError(f"need 0 <= s_flip <= 1 and r_std >= 0, got {self}")

    @property
    def oracle(self) -> bool:
        """No noise: S and R are exactly the training labels of the subgoal being executed."""
        return self.s_flip == 0.0 and self.r_std == 0.0

    def label(self, seed: int = 0) -> str:
        """`oracle`, or the noise and its seed, for reports."""
        return "oracle" if self.oracle else f"noisy s_flip={self.s_flip:g} r_std={self.r_std:g} seed={seed}"


def gold_subgoals(task: TaskRecord) -> list[Subtask]:
    """The task's structured subgoals without the final NoOp."""
    return [s for s in task.subtasks if (s.action or "").strip().lower() != NOOP]


class AlfredReplayEnvironment(Environment[TaskRecord]):
    """alfred-subgoal-replay (expert subgoals, not the AI2-THOR simulator).

    - A proposed subtask succeeds when its (action, args) equal the next gold subgoal's (normalised
      lower case; free text is not judged). Executing it costs that subgoal's expert primitive-action
      count n (`Subtask.n_actions`); R follows the positive labels 0.5 + i/(2n) and S is 1 on the
      n-th action only. The subgoal counts as done when all n actions ran and the subtask was not
      backtracked; stopping earlier (a noisy S = 1) leaves it undone.
    - Any other subtask is wrong: it runs for a budget B of actions (`failure_budget`, default the
      expert count of the gold subgoal due, or the task's mean subgoal length once all are done),
      with R following the negative labels 0.5 - i/(2B) and S = 0. When the budget ends the stream
      ends (the loop then treats the subtask as EXHAUSTED).
    - BACKTRACKED rolls the state back to the subtask's start: progress made in it is discarded;
      the actions stay counted in the path length L.
    - Noise (`SignalNoise`) comes from an RNG seeded by (seed, task), so an episode is deterministic
      per seed whatever order episodes run in.

    Metrics (`measure()`): SR = all gold subgoals done; GC = fraction of gold subgoals done (see
    `GC_DEFINITION`); PLWSR, PLWGC = metric x L*/max(L, L*), L* the expert's primitive actions.
    `success` is loose: a wrong subtask that is not backtracked joins the history while the gold
    pointer stays, so without backtracking it means "the gold sequence is an ordered subsequence of
    the plan". `strict_success` (see `STRICT_DEFINITION`) also needs every executed subtask to have
    been the next gold one (`wrong_attempts` = 0).
    """

    name = ENVIRONMENT_NAME

    def __init__(self, noise: SignalNoise | None = None, seed: int = 0,
                 failure_budget: int | None = None) -> None:
        if failure_budget is not None and failure_budget < 1:
            raise ValueError(f"failure_budget must be >= 1, got {failure_budget}")
        self.noise = noise or SignalNoise()
        self.seed = seed
        self.failure_budget = failure_budget
        self._task: TaskRecord | None = None

    # --- episode state ---

    def reset(self, task: TaskRecord) -> Observation:
        if Dataset(task.dataset) is not Dataset.ALFRED:
            raise ValueError(f"ALFRED replay needs an ALFRED task, got {task.dataset}")
        gold = gold_subgoals(task)
        if not gold:
            raise ValueError(f"task {task.source_id} has no subgoals to replay")
        for sub in gold:
            if normalise_subgoal(sub.action, sub.args) is None or not sub.n_actions or sub.n_actions < 1:
                raise ValueError(f"task {task.source_id}: subgoal {sub.text!r} lacks action or n_actions")
        self._task = task
        self._gold = gold
        self._done = 0               # gold subgoals completed, in order
        self._wrong = 0              # executed subtasks that were not the next gold subgoal
        self._actions = 0
        self._active: _Attempt | None = None
        self._rng = random.Random(f"{self.seed}:{task.dataset}:{task.split}:{task.source_id}")
        return self.observation()

    def observation(self) -> Observation:
        task = self._require_task()
        return Observation(task=task.text, caption=None, episode_id=task.source_id)

    @property
    def actions_used(self) -> int:
        return self._actions

    @property
    def expert_path_length(self) -> int:
        return sum(int(s.n_actions or 0) for s in self._gold)

    # --- subtasks ---

    def execute(self, subtask: PlanStep) -> Iterator[ActionSignal]:
        self._require_task()
        if self._active is not None:
            raise RuntimeError("execute() before the previous subtask was settled")
        matched = self._matches_next(subtask)
        length = int(self._gold[self._done].n_actions or 1) if matched else self._failure_budget()
        self._wrong += not matched
        attempt = _Attempt(matched=matched, length=length)
        self._active = attempt
        return self._stream(attempt)

    def settle(self, outcome: SubtaskOutcome) -> Settled:
        attempt = self._active
        if attempt is None:
            raise RuntimeError("settle() without a subtask being executed")
        self._active = None
        if outcome is SubtaskOutcome.BACKTRACKED:
            return Settled()  # back at the subtask's start: its progress is undone
        if attempt.matched and attempt.progress == attempt.length:
            self._done += 1
        return Settled()

    def measure(self) -> dict[str, Any]:
        task = self._require_task()
        total, expert, used = len(self._gold), self.expert_path_length, self._actions
        return {
            "environment": self.name,
            "dataset": Dataset.ALFRED.value,
            "split": task.split,
            "task": task.source_id,
            "completed": self._done,
            "total": total,
            "success": self._done == total,
            "wrong_attempts": self._wrong,
            "strict_success": self._done == total and self._wrong == 0,
            "path_length": used,
            "expert_path_length": expert,
            **alfred_episode(self._done, total, expert, used),
            "gc_definition": GC_DEFINITION,
            "signal": self.noise.label(self.seed),
        }

    # --- internals ---

    def _stream(self, attempt: _Attempt) -> Iterator[ActionSignal]:
        labels = r_labels(attempt.length, positive=attempt.matched)
        for i, r in enumerate(labels, start=1):
            if self._active is not attempt:  # settled or a new episode: a stale stream yields nothing
                return
            s = 1 if attempt.matched and i == attempt.length else 0
            self._actions += 1
            attempt.progress = i
            yield self._noisy(s, r, "expert" if attempt.matched else "random")

    def _noisy(self, s: int, r: float, action: str) -> ActionSignal:
        # Draw both every action, so the RNG stream does not depend on the noise settings being zero.
        flip = self._rng.random() < self.noise.s_flip
        jitter = self._rng.gauss(0.0, 1.0) * self.noise.r_std
        return ActionSignal(s=1 - s if flip else s, r=min(1.0, max(0.0, r + jitter)), action=action)

    def _matches_next(self, subtask: PlanStep) -> bool:
        if subtask.done or self._done >= len(self._gold):
            return False
        proposed = normalise_subgoal(subtask.action, subtask.args)
        due = self._gold[self._done]
        return proposed is not None and proposed == normalise_subgoal(due.action, due.args)

    def _failure_budget(self) -> int:
        if self.failure_budget is not None:
            return self.failure_budget
        if self._done < len(self._gold):
            return int(self._gold[self._done].n_actions or 1)
        return max(1, math.ceil(self.expert_path_length / len(self._gold)))

    def _require_task(self) -> TaskRecord:
        if self._task is None:
            raise RuntimeError("reset(task) first")
        return self._task


@dataclass
class _Attempt:
    matched: bool
    length: int
    progress: int = 0
