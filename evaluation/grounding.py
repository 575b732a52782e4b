"""`eventkg eval grounding`: how well the kg policy reads an ALFRED goal (docs/evaluation.md).

The plan model's `ground(goal)` (services/planner/alfred/grounding.py, with the word priors learnt
from the train split) against ALFRED's own reading of the trajectory, its `pddl_params`
(`plan_baselines.gold_frame`): per field (task type, object, receptacle, movable receptacle, lamp)
and all five right at once; and the named source ("the pillow from the sofa"): the share of goals
that name one, and the plan model's train hit rate (how often the agent fetched the object there),
which is the weight the source gets in the location prior.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from evaluation.plan import EvalOptions, _scene_of, _traj, check_splits
from evaluation.plan_baselines import gold_frame
from kg_schema.graph import Dataset
from services.ingest.readers import read_dataset
from services.planner.alfred.plan_model import AlfredPlanModel, PlanExample

FIELDS = {"type": "task_type", "object": "obj", "receptacle": "recep", "movable_receptacle": "mrecep",
          "lamp": "toggle"}


def evaluate_grounding(alfred_dir: Path, split: str, train_split: str = "train", use_scene: bool = False,
                       limit: int | None = None) -> dict[str, Any]:
    check_splits(EvalOptions(alfred_dir=alfred_dir, split=split, train_split=train_split))
    # Read from the train records directly, as the graph stores them: the same model the planner
    # builds from kg_api's GET /v1/tasks (tested equal), without a service to run.
    train, _ = read_dataset(Dataset.ALFRED, alfred_dir, train_split)
    model = AlfredPlanModel.build(PlanExample.of(r.text, r.task_type, ((s.action, s.args) for s in r.subtasks),
                                                 r.scene) for r in train)
    records, _ = read_dataset(Dataset.ALFRED, alfred_dir, split, limit=limit)
    scenes: dict[str, str | None] = {}
    right = dict.fromkeys(FIELDS, 0)
    all_right = named = goals = 0
    for r in records:
        gold = gold_frame(_traj(r, alfred_dir))
        frame = model.ground(r.text, _scene_of(r, alfred_dir, scenes) if use_scene else None)
        correct = {name: getattr(frame, attr) == getattr(gold, attr) for name, attr in FIELDS.items()}
        for name, hit in correct.items():
            right[name] += hit
        all_right += all(correct.values())
        named += frame.source is not None
        goals += 1
    if not goals:
        raise ValueError(f"no ALFRED goals in {alfred_dir} split {split}")
    hits, misses = model.source_hits[True], model.source_hits[False]
    return {"split": split, "train_split": train_split, "scene_priors": use_scene, "goals": goals,
            "all_right": all_right / goals, "fields": {name: n / goals for name, n in right.items()},
            "named_source_share": named / goals,
            "named_source_train_hit_rate": hits / (hits + misses) if hits + misses else None,
            "named_source_train_goals": hits + misses,
            "gold": "the trajectory's pddl_params (object_target, parent_target, mrecep_target, toggle_target)"}
