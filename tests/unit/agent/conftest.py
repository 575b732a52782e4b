"""Real ALFRED tasks for the agent tests, built from traj_data.json by a small local helper (the
project's ALFRED reader is written separately; this keeps these tests independent of it)."""

from __future__ import annotations

import json
import os
from collections import Counter
from pathlib import Path

import pytest

from kg_schema.graph import Dataset
from kg_schema.paths import DEFAULT_DATA_DIR
from kg_schema.records import Subtask, TaskRecord

DATA_DIR = Path(os.environ.get("EVENTKG_TEST_DATA", DEFAULT_DATA_DIR))
ALFRED_DIR = DATA_DIR / "alfred" / "json_2.1.0"


def alfred_task(path: Path, split: str, ann: int = 0) -> TaskRecord:
    """One annotation of an ALFRED trajectory as a TaskRecord; the final NoOp is kept (n_actions 0)
    so the replay's NoOp exclusion is exercised."""
    traj = json.loads(path.read_text())
    per_subgoal = Counter(a["high_idx"] for a in traj["plan"]["low_actions"])
    annotation = traj["turk_annotations"]["anns"][ann]
    descs = annotation["high_descs"]
    subtasks = []
    for hi in traj["plan"]["high_pddl"]:
        act = hi["discrete_action"]
        idx = hi["high_idx"]
        text = descs[idx] if idx < len(descs) else f"{act['action']} {' '.join(act['args'])}"
        subtasks.append(Subtask(text=text, action=act["action"], args=tuple(a.lower() for a in act["args"]),
                                n_actions=per_subgoal.get(idx, 0)))
    return TaskRecord(dataset=Dataset.ALFRED, split=split, source_id=f"{traj['task_id']}:{ann}",
                      text=annotation["task_desc"], subtasks=tuple(subtasks), file=str(path),
                      task_type=traj["task_type"])


def _trajectories(split: str, count: int) -> list[Path]:
    paths = sorted((ALFRED_DIR / split).glob("*/*/traj_data.json"))
    if not paths:
        pytest.fail(f"no ALFRED trajectories under {ALFRED_DIR / split} (set EVENTKG_TEST_DATA)")
    # Spread the picks over the sorted list so several task types are covered.
    step = max(1, len(paths) // count)
    return paths[::step][:count]


@pytest.fixture(scope="session")
def alfred_tasks() -> list[TaskRecord]:
    return ([alfred_task(p, "train") for p in _trajectories("train", 6)]
            + [alfred_task(p, "valid_seen") for p in _trajectories("valid_seen", 3)])


@pytest.fixture(scope="session")
def alfred_task_one(alfred_tasks: list[TaskRecord]) -> TaskRecord:
    """A task with at least 4 subgoals and a multi-action subgoal, so a wrong one costs something."""
    return next(t for t in alfred_tasks
                if len(t.subtasks) >= 5 and max(s.n_actions or 0 for s in t.subtasks) >= 4)
