"""What a planner proposes and the minimal interface the episode loop needs from one.

The loop stays synchronous and transport-free: an HTTP planner client, a local LLM or a scripted
baseline all plug in by implementing `Planner`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from kg_schema.records import Subtask


@dataclass(frozen=True)
class PlanStep(Subtask):
    """The planner's answer as the agent sees it: a subtask, or the end of the plan (`done=True`,
    other fields ignored). `action`/`args` are the structured subgoal where the dataset has one
    (ALFRED high_pddl); environments that judge structured subgoals need them."""

    done: bool = False


class Planner(Protocol):
    """Plans one subtask at a time (paper eq. 4: T_{i+1} = LLM(D, V, H, L)).

    - `task`: D, the coarse instruction; `caption`: V, a text caption of the current view or None.
    - `history`: H, the subtasks completed so far, in order (failed attempts are not in it).
    - `last_subtask`: the last effective (completed) subtask, `history[-1]`, or None at the start;
      the planner retrieves L from the knowledge graph with it.
    """

    def next(self, task: str, caption: str | None, history: Sequence[PlanStep],
             last_subtask: PlanStep | None) -> PlanStep:
        """The next subtask after `last_subtask`, or a `done=True` step when the task is complete."""
        ...

    def replan(self, task: str, caption: str | None, history: Sequence[PlanStep],
               last_subtask: PlanStep | None, failed_subtask: PlanStep, reason: str) -> PlanStep:
        """A replacement for `failed_subtask`, which the controller judged failing for `reason`
        (a `services.agent.backtracking.Reason` value). The agent is back at the failed subtask's
        start, so the context is the same as when it was planned."""
        ...
