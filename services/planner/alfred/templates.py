"""Words for a subgoal that the graph has no sentence for."""

from __future__ import annotations

_TEMPLATES = {
    "GotoLocation": "go to the {0}",
    "PickupObject": "pick up the {0}",
    "PutObject": "put the {0} in the {1}",
    "CleanObject": "clean the {0} in the sink",
    "HeatObject": "heat the {0} in the microwave",
    "CoolObject": "cool the {0} in the fridge",
    "SliceObject": "slice the {0}",
    "ToggleObject": "turn on the {0}",
}

# Arity of each ALFRED subgoal action (high_pddl discrete_action), NoOp excluded.
ARITY = {"GotoLocation": 1, "PickupObject": 1, "PutObject": 2, "CleanObject": 1, "HeatObject": 1,
         "CoolObject": 1, "SliceObject": 1, "ToggleObject": 1}


def describe(action: str, args: tuple[str, ...]) -> str:
    try:
        return _TEMPLATES[action].format(*args)
    except (KeyError, IndexError):
        return " ".join((action, *args))
