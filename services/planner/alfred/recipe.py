"""The planD baseline of the kg policy: a fixed recipe per task type, no graph, no statistics.

The goal is grounded with the vocabulary's defaults; where the object is to be found is unknown
without the graph, so navigation to find it goes to the countertop (a stated guess).
"""

from __future__ import annotations

from collections.abc import Sequence

from kg_schema.records import Subgoal
from services.planner.alfred import grounding as g
from services.planner.alfred.roles import Roles, instantiate

FIND = "GotoLocation countertop"
_FETCH = (FIND, "PickupObject O")
_PLACE = ("GotoLocation R", "PutObject O R")
_SLICE = (FIND, "PickupObject K", "SliceObject O", "PutObject K countertop")
_TRANSFORM = {g.HEAT: ("GotoLocation microwave", "HeatObject O"),
              g.COOL: ("GotoLocation fridge", "CoolObject O"),
              g.CLEAN: ("GotoLocation sinkbasin", "CleanObject O")}


def recipe(frame: g.TaskFrame) -> list[Subgoal]:
    t = frame.task_type
    if t == g.LOOK_AT:
        tokens: tuple[str, ...] = (*_FETCH, "GotoLocation T", "ToggleObject T")
    elif t == g.PICK_TWO:
        tokens = (*_FETCH, *_PLACE, *_FETCH, *_PLACE)
    elif t == g.MOVABLE:
        tokens = (*_FETCH, "GotoLocation M", "PutObject O M", "PickupObject M", "GotoLocation R",
                  "PutObject M R")
    else:
        tokens = (*_FETCH, *_TRANSFORM.get(t, ()), *_PLACE)
    if frame.sliced:
        tokens = (*_SLICE, *tokens)
    roles = Roles(obj=frame.obj, recep=frame.recep or "countertop", mrecep=frame.mrecep or "bowl",
                  toggle=frame.toggle or "desklamp", knife="butterknife")
    return [s for s in (instantiate(t, roles) for t in tokens) if s is not None]


def next_from_recipe(frame: g.TaskFrame, done: Sequence[Subgoal]) -> Subgoal | None:
    plan = recipe(frame)
    return plan[len(done)] if len(done) < len(plan) else None
