"""The train plans the plan model learns from: the ALFRED records the graph is built from.

The scene of a train record is read from its task folder name, which ALFRED writes as
`<task type>-<object>-<mrecep>-<receptacle>-<scene number>` (FloorPlan<scene number>).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

from kg_schema.graph import Dataset
from kg_schema.records import TaskRecord
from services.ingest.readers import read_dataset
from services.planner.alfred.plan_model import AlfredPlanModel, PlanExample

log = logging.getLogger(__name__)


def scene_of(record: TaskRecord) -> str | None:
    folder = record.source_id.split("/", 1)[0]
    number = folder.rsplit("-", 1)[-1]
    return f"FloorPlan{number}" if number.isdigit() else None


def example_of(record: TaskRecord) -> PlanExample:
    plan = tuple((s.action, tuple(s.args or ())) for s in record.subtasks if s.action and s.action != "NoOp")
    return PlanExample(record.text, record.task_type, plan, scene_of(record))


def load_plan_model(data_dir: Path, split: str = "train", limit: int | None = None) -> AlfredPlanModel:
    started = time.perf_counter()
    records, _ = read_dataset(Dataset.ALFRED, data_dir, split, limit=limit)
    model = AlfredPlanModel.build(example_of(r) for r in records)
    log.info("ALFRED plan model: %d %s plans in %.1fs", model.examples, split, time.perf_counter() - started)
    return model
