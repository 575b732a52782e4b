"""Plans in terms of roles: the same plan shape for "heat an apple" and "heat a potato".

A subgoal's args are replaced by the role they play in the task (O the object, R the final
receptacle, M a movable receptacle, T the lamp, K the knife); navigation targets become `?`, because
where to go is a separate question (answered by the location prior from what is done next).
Appliances (microwave, fridge, sinkbasin) stay literal: the task type fixes them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from kg_schema.records import Subgoal
from services.planner.alfred.grounding import MOVABLE
from services.planner.alfred.vocabulary import KNIVES

GOTO = "GotoLocation"
END = "<end>"
ANYWHERE = "?"


@dataclass(frozen=True)
class Roles:
    obj: str | None = None
    recep: str | None = None
    mrecep: str | None = None
    toggle: str | None = None
    knife: str | None = None

    def by_role(self) -> dict[str, str]:
        pairs = {"O": self.obj, "M": self.mrecep, "R": self.recep, "T": self.toggle, "K": self.knife}
        return {k: v for k, v in pairs.items() if v}


def roles_of_plan(task_type: str | None, plan: Sequence[Subgoal]) -> Roles:
    """The roles a train plan's args play, read from the plan itself (no pddl_params needed)."""
    picks = [args[0] for action, args in plan if action == "PickupObject" and args]
    sliced = [args[0] for action, args in plan if action == "SliceObject" and args]
    puts = [args for action, args in plan if action == "PutObject" and len(args) >= 2]
    toggles = [args[0] for action, args in plan if action == "ToggleObject" and args]
    knife = next((p for p in picks if p in KNIVES), None) if sliced else None
    obj = sliced[0] if sliced else next((p for p in picks if p != knife), None)
    mrecep = puts[0][1] if task_type == MOVABLE and puts else None
    recep = puts[-1][1] if puts else None
    if task_type == MOVABLE and mrecep == recep:
        mrecep = None
    return Roles(obj=obj, recep=recep, mrecep=mrecep, toggle=toggles[-1] if toggles else None, knife=knife)


def abstract(subgoal: Subgoal, roles: Roles) -> str:
    """One subgoal as a role token, e.g. "PutObject O R", "GotoLocation ?", "HeatObject O"."""
    action, args = subgoal
    if action == GOTO:
        return f"{GOTO} {ANYWHERE}"
    names = roles.by_role()
    parts = [action]
    for arg in args:
        role = next((r for r, v in names.items() if v == arg), None)
        parts.append(role or arg)
    return " ".join(parts)


def abstract_plan(plan: Sequence[Subgoal], roles: Roles) -> tuple[str, ...]:
    return tuple(abstract(s, roles) for s in plan)


def instantiate(token: str, roles: Roles) -> Subgoal | None:
    """A role token back to a subgoal; None when a role it needs is unknown or it is a `?` target."""
    action, *parts = token.split()
    names = roles.by_role()
    args = []
    for part in parts:
        if part == ANYWHERE:
            return None
        value = names.get(part, part if part not in ("O", "R", "M", "T", "K") else None)
        if value is None:
            return None
        args.append(value)
    return action, tuple(args)
