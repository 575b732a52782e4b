"""The record types every layer shares: one coarse task and its ordered subtasks.

Readers produce them, the loader writes them, the planner reasons over them and the agent executes
them. A subtask's structured subgoal (ALFRED `high_pddl`) is compared through `normalise_subgoal`,
the one normalisation the project uses.
"""

from __future__ import annotations

from dataclasses import dataclass

from kg_schema.graph import Dataset

#: An ALFRED subgoal: (action, args), e.g. ("PickupObject", ("apple",)).
Subgoal = tuple[str, tuple[str, ...]]

NOOP = "noop"  # ALFRED's final high_pddl entry: no subtask


def normalise_subgoal(action: str | None, args: tuple[str, ...] | list[str] | None) -> Subgoal | None:
    """The comparison key of a subgoal: action and args stripped and lower-cased; None without an action."""
    if not action or not action.strip():
        return None
    return action.strip().lower(), tuple(a.strip().lower() for a in (args or ()))


@dataclass(frozen=True)
class Subtask:
    text: str
    action: str | None = None          # ALFRED: high_pddl discrete_action.action
    args: tuple[str, ...] | None = None  # ALFRED: discrete_action.args (lower-cased)
    n_actions: int | None = None       # primitive actions (ALFRED low_actions) or path edges (R2R/REVERIE)
    # The object classes where the subtask ends: ALFRED its subgoal's objects and receptacles,
    # R2R/REVERIE the names REVERIE's boxes annotate at its end viewpoint. None: not known.
    end_objects: tuple[str, ...] | None = None

    @property
    def subgoal(self) -> Subgoal | None:
        """(action, args) as written, or None when the subtask has no structured subgoal."""
        return (self.action, tuple(self.args or ())) if self.action else None

    @property
    def subgoal_key(self) -> Subgoal | None:
        return normalise_subgoal(self.action, self.args)

    def same_as(self, other: Subtask) -> bool:
        """Same subgoal (ALFRED) or, without one on either side, the same words."""
        mine, theirs = self.subgoal_key, other.subgoal_key
        if mine is not None and theirs is not None:
            return mine == theirs
        return self.text.strip().lower() == other.text.strip().lower()


@dataclass(frozen=True)
class TaskRecord:
    dataset: Dataset
    split: str
    source_id: str                     # unique within dataset+split, stable across runs
    text: str                          # the coarse task
    subtasks: tuple[Subtask, ...]
    file: str = ""                     # provenance: the file it came from
    scan: str | None = None            # R2R/REVERIE Matterport3D scan
    task_type: str | None = None       # ALFRED task type
    scene: str | None = None           # ALFRED scene (FloorPlan<n>, from the task folder name)
    path: tuple[str, ...] | None = None  # R2R/REVERIE viewpoint path
