"""The end-knowledge probe: AUC of a step's end viewpoint against the path's other viewpoints."""

from __future__ import annotations

import pytest

from evaluation.end_probe import probe
from kg_schema.graph import Dataset
from kg_schema.records import Subtask, TaskRecord


def _task(*steps: tuple[str, int]) -> TaskRecord:
    subtasks = tuple(Subtask(text=t, n_actions=n) for t, n in steps)
    n = sum(s.n_actions or 0 for s in subtasks)
    return TaskRecord(Dataset.R2R, "dev-unseen", "1_0", "go to the sink", subtasks, scan="s",
                      path=tuple(f"v{i}" for i in range(n + 1)))


OBJECTS = {"v0": ("bed",), "v1": ("sofa",), "v2": ("sink", "towel"), "v3": ("sofa",)}


def test_a_concept_that_ends_near_the_right_objects_ranks_the_end_first():
    task = _task(("walk into the bathroom", 2), ("stop at the door", 1))
    shares = {"enter bathroom": {"sink": 0.8, "towel": 0.5}}
    result = probe([task], lambda ds, key: shares.get(key, {}), lambda scan, vp: OBJECTS[vp])
    assert result["steps"] == 2 and result["last_steps"] == 1
    # Step 1 ends at v2 (sink, towel): the graph scores it above v0, v1, v3; words find nothing.
    # Step 2 ("stop at the door", unknown to the graph) ends at v3: every scorer ties there.
    assert result["auc"]["graph"] == pytest.approx((3 + 1.5) / 6)
    assert result["auc"]["words"] == pytest.approx(0.5)
    assert result["auc_last"]["graph"] == pytest.approx(0.5)
    assert result["steps_with_known_concept"] == 1


def test_words_count_object_names_the_step_mentions():
    task = _task(("walk past the sofa", 1))
    result = probe([task], lambda ds, key: {}, lambda scan, vp: OBJECTS[vp])
    assert result["auc"]["words"] == 1.0 and result["auc"]["graph"] == 0.5
    assert result["auc"]["both"] == 1.0
