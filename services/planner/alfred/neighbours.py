"""What the train tasks whose goals are closest to this one say about its arguments.

The similar tasks come from kg_api's task vector index with their whole chains (`POST
/v1/retrieve/start` with `chains`). Only those of the goal's task type are read (a neighbour that did
something else names other things), the `k` most similar first:
- `word_hints`: how much similarity mass each ALFRED class has among their subgoal args, so a word
  naming several classes ("table", "lamp", "knife") is read as the class the neighbours used;
- `fill_roles`: an object or receptacle the goal leaves unsaid is the one the neighbours used
  (the receptacle from neighbours with the same object), and so is a sliced goal's knife (goals
  rarely say which; a scene holds a knife, a butter knife or both);
- `agreed_roles`: a role the goal names that none of the neighbours used is the one most of them
  used: the annotator's word for another class ("cup" for a mug, "salt shaker" for the pepper
  shaker, "the table" of a goal set at a side table).
Measured on valid_seen and train-holdout (docs/evaluation.md): the goal's reading is where the
count priors lose most, and what similar goals were annotated with is evidence the priors average away.
"""

from __future__ import annotations

from collections import Counter, defaultdict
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


def agreed_roles(frame: TaskFrame, neighbours: Sequence[SimilarPlan], quorum: int) -> TaskFrame:
    """The frame with each role it names replaced by the value at least `quorum` neighbours used, when
    none of them used the goal's own (the rules read the word right, the annotator meant another class)."""
    if quorum <= 0:
        return frame
    theirs = [roles_of_plan(plan.task_type, plan.plan) for plan in neighbours]
    for name in _NAMED_ROLES:
        mine = getattr(frame, name)
        used = [getattr(roles, name) for roles in theirs]
        if mine is None or mine in used:
            continue
        counts = Counter(v for v in used if v)
        if counts:
            value, n = max(counts.items(), key=lambda kv: (kv[1], kv[0]))
            if n >= quorum:
                frame = replace(frame, **{name: value})
    return frame


def _best(votes: dict[str, float]) -> str:
    return max(votes.items(), key=lambda kv: (kv[1], kv[0]))[0]
