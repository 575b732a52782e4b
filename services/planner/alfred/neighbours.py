"""What the train tasks whose goals are closest to this one say about its arguments.

The similar tasks come from kg_api's task vector index with their whole chains (`POST
/v1/retrieve/start` with `chains`). Only those of the goal's task type are read (a neighbour that did
something else names other things), the `k` most similar first:
- `word_hints`: how much similarity mass each ALFRED class has among their subgoal args, so a word
  naming several classes ("table", "lamp", "knife") is read as the class the neighbours used;
- `fill_roles`: an object or receptacle the goal leaves unsaid is the one the neighbours used
  (the receptacle from neighbours with the same object), and so is a sliced goal's knife (goals
  rarely say which; a scene holds a knife, a butter knife or both);
- `role_hints`: the same mass per role (the object, the receptacle, ..., where the object was
  fetched), asked first for a word whose role in the goal is known;
- `agreed_roles`: a role the goal names that none of the neighbours used is the one that holds a
  majority of their similarity mass: the annotator's word for another class ("cup" for a mug, "salt
  shaker" for the pepper shaker, "the table" of a goal set at a side table);
- `unanimous_type`: when the k most similar tasks of any type all share one task type (and the
  goal's words name no transformation, `KgPolicy.frame`), the goal is read as that type (its words
  may not say it: "put a mug on the table" of a movable-receptacle task).
Measured on valid_seen and train-holdout (docs/evaluation.md): the goal's reading is where the
count priors lose most, and what similar goals were annotated with is evidence the priors average away.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from services.planner.alfred.grounding import TaskFrame
from services.planner.alfred.plan_model import fetch_location
from services.planner.alfred.roles import roles_of_plan
from services.planner.policies.base import SimilarPlan


def same_type(similar: Sequence[SimilarPlan], task_type: str, k: int) -> list[SimilarPlan]:
    """The `k` most similar tasks of `task_type` (`similar` is most similar first)."""
    return [p for p in similar if p.task_type == task_type][:k]


def unanimous_type(similar: Sequence[SimilarPlan], k: int) -> str | None:
    """The task type of the `k` most similar tasks when they all share one (None otherwise, or with
    fewer than k): the goal's words may not say it ("put a mug on the table" of a movable-receptacle
    task), and k similar goals agreeing is evidence the rules' reading lacks."""
    types = {p.task_type for p in similar[:k]}
    return types.pop() if k > 0 and len(similar) >= k and len(types) == 1 else None


def word_hints(neighbours: Sequence[SimilarPlan]) -> dict[str, float]:
    """Similarity mass per class among the neighbours' subgoal args (each neighbour counts once per class)."""
    hints: defaultdict[str, float] = defaultdict(float)
    for plan in neighbours:
        for name in {a for _, args in plan.plan for a in args}:
            hints[name] += plan.score
    return dict(hints)


def role_hints(neighbours: Sequence[SimilarPlan]) -> dict[str, dict[str, float]]:
    """Similarity mass per class in each role of the neighbours' plans (O, R, M, T, K; S: where the
    object was fetched), for a word whose role in the goal is known."""
    hints: defaultdict[str, defaultdict[str, float]] = defaultdict(lambda: defaultdict(float))
    for plan in neighbours:
        roles = roles_of_plan(plan.task_type, plan.plan)
        for role, name in roles.by_role().items():
            hints[role][name] += plan.score
        fetched = fetch_location(plan.plan, roles.obj)
        if fetched:
            hints["S"][fetched] += plan.score
    return {role: dict(weights) for role, weights in hints.items()}


def fill_roles(frame: TaskFrame, neighbours: Sequence[SimilarPlan]) -> TaskFrame:
    """The frame with a missing object, receptacle or (sliced) knife taken from the neighbours (most
    similarity mass)."""
    objs: defaultdict[str, float] = defaultdict(float)
    receps: defaultdict[str, float] = defaultdict(float)
    knives: defaultdict[str, float] = defaultdict(float)
    for plan in neighbours:
        roles = roles_of_plan(plan.task_type, plan.plan)
        if frame.obj is None and roles.obj:
            objs[roles.obj] += plan.score
        if frame.recep is None and roles.recep and (frame.obj is None or roles.obj == frame.obj):
            receps[roles.recep] += plan.score
        if frame.sliced and frame.knife is None and roles.knife:
            knives[roles.knife] += plan.score
    if objs:
        frame = replace(frame, obj=_best(objs))
    if receps:
        frame = replace(frame, recep=_best(receps))
    if knives:
        frame = replace(frame, knife=_best(knives))
    return frame


_NAMED_ROLES = ("obj", "recep", "mrecep", "toggle")
MAJORITY = 0.5  # of the neighbours' similarity mass


def agreed_roles(frame: TaskFrame, neighbours: Sequence[SimilarPlan], share: float = MAJORITY) -> TaskFrame:
    """The frame with each role it names replaced by the value that holds at least `share` of the
    neighbours' similarity mass, when none of them used the goal's own (the rules read the word
    right, the annotator meant another class). Weighted by similarity, not counted: the closest
    goals are the likeliest to be annotated alike (docs/experiments.md)."""
    theirs = [roles_of_plan(plan.task_type, plan.plan) for plan in neighbours]
    total = sum(plan.score for plan in neighbours)
    for name in _NAMED_ROLES:
        mine = getattr(frame, name)
        used = [getattr(roles, name) for roles in theirs]
        if mine is None or mine in used:
            continue
        mass: defaultdict[str, float] = defaultdict(float)
        for plan, value in zip(neighbours, used, strict=True):
            if value:
                mass[value] += plan.score
        if mass and total > 0:
            value, weight = max(mass.items(), key=lambda kv: (kv[1], kv[0]))
            if weight >= share * total:
                role: dict[str, Any] = {name: value}  # a str field; mypy cannot tell which
                frame = replace(frame, **role)
    return frame


def _best(votes: dict[str, float]) -> str:
    return max(votes.items(), key=lambda kv: (kv[1], kv[0]))[0]
