"""What the train tasks whose goals are closest to this one say about its arguments.

The similar tasks come from kg_api's task vector index with their whole chains (`POST
/v1/retrieve/start` with `chains`). Only those of the goal's task type are read (a neighbour that did
something else names other things), the `k` most similar first:
- `word_hints`: how much similarity mass each ALFRED class has among their subgoal args, so a word
  naming several classes ("table", "lamp", "knife") is read as the class the neighbours used;
- `fill_roles`: an object or receptacle the goal leaves unsaid is the one the neighbours used
  (the receptacle from neighbours with the same object).
Measured on valid_seen (docs/evaluation.md): the goal's reading is where the count priors lose
most, and what similar goals were annotated with is evidence the priors average away.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import replace

from services.planner.alfred.grounding import TaskFrame
from services.planner.alfred.roles import roles_of_plan
from services.planner.policies.base import SimilarPlan


def same_type(similar: Sequence[SimilarPlan], task_type: str, k: int) -> list[SimilarPlan]:
    """The `k` most similar tasks of `task_type` (`similar` is most similar first)."""
    return [p for p in similar if p.task_type == task_type][:k]


def word_hints(neighbours: Sequence[SimilarPlan]) -> dict[str, float]:
    """Similarity mass per class among the neighbours' subgoal args (each neighbour counts once per class)."""
    hints: defaultdict[str, float] = defaultdict(float)
    for plan in neighbours:
        for name in {a for _, args in plan.plan for a in args}:
            hints[name] += plan.score
    return dict(hints)


def fill_roles(frame: TaskFrame, neighbours: Sequence[SimilarPlan]) -> TaskFrame:
    """The frame with a missing object or receptacle taken from the neighbours (most similarity mass)."""
    if frame.obj is not None and frame.recep is not None:
        return frame
    objs: defaultdict[str, float] = defaultdict(float)
    receps: defaultdict[str, float] = defaultdict(float)
    for plan in neighbours:
        roles = roles_of_plan(plan.task_type, plan.plan)
        if frame.obj is None and roles.obj:
            objs[roles.obj] += plan.score
        if frame.recep is None and roles.recep and (frame.obj is None or roles.obj == frame.obj):
            receps[roles.recep] += plan.score
    if objs:
        frame = replace(frame, obj=_best(objs))
    if receps:
        frame = replace(frame, recep=_best(receps))
    return frame


def _best(votes: dict[str, float]) -> str:
    return max(votes.items(), key=lambda kv: (kv[1], kv[0]))[0]
