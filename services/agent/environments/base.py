"""The environment contract of the episode engine (services.agent.episode).

An environment executes one subtask as a stream of primitive actions, each with the small model's
signals (S, R); the engine feeds them to the backtracking controller and stops pulling when it
decides. It then tells the environment how the subtask ended (`settle`), so the environment can roll
its state back on a backtrack. Actions consumed always count, rolled back or not. Two environments
implement it: the ALFRED subgoal replay and navigation on the Matterport3D graphs.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Generic, TypeVar

from services.agent.plan import PlanStep

E = TypeVar("E")  # what an episode is made from: a TaskRecord (ALFRED), a NavEpisode (R2R, REVERIE)


@dataclass(frozen=True)
class Observation:
    task: str                   # D: the coarse task text
    caption: str | None = None  # V: a caption of the current view, when the environment has one
    episode_id: str = ""        # the episode's id in its dataset (for results)


@dataclass(frozen=True)
class ActionSignal:
    """The small model's output 2 after one decision: a primitive action, or stopping."""

    s: int      # 1 when it judges the subtask done
    r: float    # probability the subtask is going to be completed
    action: str = ""  # the primitive action taken, for traces (may be empty)
    stop: bool = False   # the model ended the episode where it stands (no action; S and R unread)
    moved: bool = True   # an action was taken (its R is one of the attempt's readings)


class SubtaskOutcome(StrEnum):
    DONE = "done"              # the controller said DONE (S = 1)
    BACKTRACKED = "backtracked"  # the controller said BACKTRACK: roll back (the environment's rule)
    STOPPED = "stopped"        # the model stopped: the episode ends where the agent stands
    EXHAUSTED = "exhausted"    # the action stream ended without a decision
    CUT = "cut"                # the episode's action budget ended it


@dataclass(frozen=True)
class Settled:
    walked_back: int = 0       # actions spent returning after a backtrack


@dataclass(frozen=True)
class Finish:
    """What an environment did after the last subtask, and the path it ended with."""

    rewound: int = 0                       # actions of an end-of-episode rewind (0: none)
    trajectory: tuple[str, ...] = ()       # where the agent went, for environments with places


class Environment(ABC, Generic[E]):
    """One episode at a time: `reset`, then per subtask `execute` + `settle`, then `finish`, `measure`."""

    #: What the environment is, honestly; copied into every result it produces.
    name: str

    @abstractmethod
    def reset(self, episode: E) -> Observation:
        """Start an episode; only the coarse text (and a caption) go to the agent."""

    @abstractmethod
    def observation(self) -> Observation:
        """The current observation (the caption may change as the agent moves)."""

    @abstractmethod
    def execute(self, subtask: PlanStep) -> Iterator[ActionSignal]:
        """Run `subtask`: one item per primitive action consumed. The consumer may stop early;
        ending the iterator means the small model has no more actions for it (its budget)."""

    @abstractmethod
    def settle(self, outcome: SubtaskOutcome) -> Settled:
        """End the subtask last executed. BACKTRACKED restores the state the environment's retry rule says."""

    @property
    @abstractmethod
    def actions_used(self) -> int:
        """Primitive actions consumed in this episode, including rolled-back ones (path length L)."""

    @property
    def actions_left(self) -> int | None:
        """Actions the environment's own budget still allows (None: no budget of its own)."""
        return None

    def finish(self, last: SubtaskOutcome | None) -> Finish:
        """End the episode after its last subtask (`last`: how that one ended; None: none ran)."""
        return Finish()

    @abstractmethod
    def measure(self) -> dict[str, Any]:
        """The episode's metrics so far, with an `"environment": name` field."""
