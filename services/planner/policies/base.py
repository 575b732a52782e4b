"""What every policy sees (the paper's D, V, H, L) and what it answers."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from kg_schema.graph import Dataset
from services.planner.schemas import Candidate, PlanMode

Subgoal = tuple[str, tuple[str, ...]]


@dataclass(frozen=True)
class Step:
    text: str
    action: str | None = None
    args: tuple[str, ...] | None = None

    @property
    def subgoal(self) -> Subgoal | None:
        return (self.action, tuple(self.args or ())) if self.action else None

    def same_as(self, other: Step) -> bool:
        """Same subgoal (ALFRED) or, without one, the same words."""
        if self.subgoal is not None and other.subgoal is not None:
            return _norm_subgoal(self.subgoal) == _norm_subgoal(other.subgoal)
        return self.text.strip().lower() == other.text.strip().lower()


def _norm_subgoal(s: Subgoal) -> Subgoal:
    return s[0].strip().lower(), tuple(a.strip().lower() for a in s[1])


@dataclass(frozen=True)
class PlanContext:
    task: str                       # D
    caption: str | None             # V
    history: tuple[Step, ...]       # H
    dataset: Dataset
    mode: PlanMode
    scene: str | None = None
    failed: Step | None = None      # on re-plan: the subtask judged failing
    reason: str | None = None
    earlier_failures: tuple[Step, ...] = ()  # earlier failed attempts at the same step

    @property
    def failures(self) -> tuple[Step, ...]:
        """Every subtask that failed at this step: none of them is to be proposed again."""
        return ((self.failed,) if self.failed is not None else ()) + self.earlier_failures

    @property
    def subgoals(self) -> list[Subgoal]:
        return [s.subgoal for s in self.history if s.subgoal is not None]


@dataclass(frozen=True)
class Decision:
    step: Step | None               # None: the task is done
    fallback: bool = False
    fallback_reason: str | None = None
    grounding: dict[str, Any] | None = None

    @property
    def done(self) -> bool:
        return self.step is None


class Policy(Protocol):
    name: str

    async def decide(self, ctx: PlanContext, candidates: Sequence[Candidate]) -> Decision: ...


def candidate_step(c: Candidate) -> Step:
    return Step(c.text, c.action, tuple(c.args) if c.args is not None else None)
