"""The planner prompt (paper eq. 4 and its prompt figure): D, V, H, L and, on re-plan, the failure.

planD leaves L out. ALFRED answers are asked in one fixed line format that `parse` reads:
    SUBGOAL: <Action>(<arg>[, <arg>]) | <the subtask in words>
or `DONE` when the task is complete.
"""

from __future__ import annotations

from collections.abc import Sequence

from kg_schema.graph import Dataset
from kg_schema.records import Subtask
from services.planner.alfred.templates import ARITY
from services.planner.policies.base import PlanContext
from services.planner.schemas import Candidate, PlanMode

SYSTEM_ALFRED = (
    "You are the high-level planner of a household robot (ALFRED). Decompose the task into subgoals, "
    "one at a time. Actions: " + ", ".join(f"{a}({'obj' if n == 1 else 'obj, receptacle'})"
                                           for a, n in ARITY.items()) + ". "
    "Args are lower-case ALFRED object names without spaces (e.g. countertop, sinkbasin, butterknife). "
    "Answer with exactly one line:\nSUBGOAL: Action(arg) | the subtask in words\n"
    "or the single word DONE when the task is complete."
)
SYSTEM_VLN = (
    "You are the high-level planner of a navigation agent. Decompose the task into short subtasks, one at "
    "a time. Answer with exactly one line:\nSUBTASK: the next subtask in words\n"
    "or the single word DONE when the task is complete."
)


def _step_line(step: Subtask) -> str:
    if step.action:
        return f"{step.action}({', '.join(step.args or ())}) | {step.text}"
    return step.text


def _candidate_line(c: Candidate) -> str:
    head = f"{c.action}({', '.join(c.args or ())}) | {c.text}" if c.action else c.text
    return f"- after \"{c.via}\": {head} (seen {c.count} times)"


def build_messages(ctx: PlanContext, candidates: Sequence[Candidate],
                   feedback: str | None = None) -> list[dict[str, str]]:
    """Chat messages for one planning call; `feedback` explains why the previous answer was refused."""
    lines = [f"Task: {ctx.task}"]
    if ctx.caption:
        lines.append(f"Current view: {ctx.caption}")
    if ctx.history:
        lines.append("Subtasks done so far:")
        lines += [f"{i}. {_step_line(s)}" for i, s in enumerate(ctx.history, 1)]
    else:
        lines.append("Subtasks done so far: none (this is the first subtask).")
    if ctx.mode is not PlanMode.PLAN_D and candidates:
        lines.append("In similar situations the knowledge graph says these subtasks came next:")
        lines += [_candidate_line(c) for c in candidates[:10]]
    if ctx.failed is not None:
        lines.append(f"The subtask \"{_step_line(ctx.failed)}\" was attempted and failed ({ctx.reason}). "
                     "Propose a different subtask for this step.")
        if ctx.earlier_failures:
            lines.append("These also failed at this step: " + "; ".join(_step_line(s) for s in ctx.earlier_failures))
    if feedback:
        lines.append(f"Your previous answer could not be used: {feedback}")
    lines.append("What is the next subtask?")
    system = SYSTEM_ALFRED if ctx.dataset is Dataset.ALFRED else SYSTEM_VLN
    return [{"role": "system", "content": system}, {"role": "user", "content": "\n".join(lines)}]
