"""The environment contract of the episode loop.

An environment executes one subtask as a stream of primitive actions, each with the small model's
signals (S, R); the loop feeds them to the backtracking controller and stops pulling when it decides.
It then tells the environment how the subtask ended (`settle`), so the environment can roll its state
back to the subtask's start on a backtrack. Actions consumed always count, rolled back or not.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from kg_schema.records import TaskRecord
from services.agent.plan import PlanStep


@dataclass(frozen=True)
class Observation:
    task: str                   # D: the coarse task text
    caption: str | None = None  # V: a caption of the current view, when the environment has one


@dataclass(frozen=True)
class ActionSignal:
    """The small model's output 2 after one primitive action."""

    s: int      # 1 when it judges the subtask done
    r: float    # probability the subtask is going to be completed
    action: str = ""  # the primitive action taken, for traces (may be empty)


class SubtaskOutcome(StrEnum):
    DONE = "done"              # the controller said DONE (S = 1)
    BACKTRACKED = "backtracked"  # the controller said BACKTRACK: roll back to the subtask's start
    EXHAUSTED = "exhausted"    # the action stream ended (budget spent) without a decision
    CUT = "cut"                # the episode's action limit stopped it mid-way


class Environment(ABC):
    """One task at a time: `reset(task)`, then per subtask `execute` + `settle`, then `measure`."""

    #: What the environment is, honestly; copied into every result it produces.
    name: str

    @abstractmethod
    def reset(self, task: TaskRecord) -> Observation:
        """Start an episode of `task`; only the coarse text (and a caption) go to the agent."""

    @abstractmethod
    def observation(self) -> Observation:
        """The current observation (the caption may change as the agent moves)."""

    @abstractmethod
    def execute(self, subtask: PlanStep) -> Iterator[ActionSignal]:
        """Run `subtask`: one item per primitive action consumed. The consumer may stop early;
        ending the iterator means the small model has no more actions for it (its budget)."""

    @abstractmethod
    def settle(self, outcome: SubtaskOutcome) -> None:
        """End the subtask last executed. BACKTRACKED restores the state at its start."""

    @property
    @abstractmethod
    def actions_used(self) -> int:
        """Primitive actions consumed in this episode, including rolled-back ones (path length L)."""

    @abstractmethod
    def measure(self) -> dict[str, Any]:
        """The episode's metrics so far, with an `"environment": name` field."""
