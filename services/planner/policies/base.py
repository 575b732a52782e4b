"""What every policy sees (the paper's D, V, H, L) and what it answers."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from kg_schema.graph import Dataset
from kg_schema.records import Subgoal, Subtask
from services.planner.schemas import Candidate, PlanMode


@dataclass(frozen=True)
class SimilarPlan:
    """A train task whose goal is close to this one, with its whole subgoal chain (NoOp excluded;
    ALFRED) or its steps' texts (R2R/REVERIE, whose steps carry no subgoal)."""

    text: str
    score: float
    task_type: str | None
    plan: tuple[Subgoal, ...]
    scene: str | None = None  # ALFRED's FloorPlan<n>
    steps: tuple[str, ...] = ()  # every step's text, in order
    dataset: str | None = None


@dataclass(frozen=True)
class PlanContext:
    task: str                       # D
    caption: str | None             # V
    history: tuple[Subtask, ...]       # H
    dataset: Dataset
    mode: PlanMode
    scene: str | None = None
    failed: Subtask | None = None      # on re-plan: the subtask judged failing
    reason: str | None = None
    earlier_failures: tuple[Subtask, ...] = ()  # earlier failed attempts at the same step
    similar: tuple[SimilarPlan, ...] = ()  # similar tasks, their chains (planS/planF; R2R/REVERIE: at the start)

    @property
    def failures(self) -> tuple[Subtask, ...]:
        """Every subtask that failed at this step: none of them is to be proposed again."""
        return ((self.failed,) if self.failed is not None else ()) + self.earlier_failures

    @property
    def subgoals(self) -> list[Subgoal]:
        return [s.subgoal for s in self.history if s.subgoal is not None]


@dataclass(frozen=True)
class Decision:
    step: Subtask | None               # None: the task is done
    fallback: bool = False
    fallback_reason: str | None = None
    grounding: dict[str, Any] | None = None

    @property
    def done(self) -> bool:
        return self.step is None


class Policy(Protocol):
    name: str

    async def decide(self, ctx: PlanContext, candidates: Sequence[Candidate]) -> Decision: ...


def candidate_step(c: Candidate) -> Subtask:
    return Subtask(c.text, c.action, tuple(c.args) if c.args is not None else None)
