"""ALFRED reader: one task per human annotation of a trajectory.

Layout: `<data_dir>/alfred/json_2.1.0/<split>/<task folder>/<trial folder>/traj_data.json` (`data_dir`
may also be the `alfred/` or `json_2.1.0/` folder, or a single traj_data.json). Splits are the folder
names (`train`, `valid_seen`, ...); `val_seen`/`val_unseen` are accepted for `valid_*`.

Each `turk_annotations.anns[j]` gives one TaskRecord, source_id `<task folder>/<trial folder>/ann<j>`:
the coarse task is `task_desc`, the subtasks are `high_descs` aligned in order with the subgoals of
`plan.high_pddl` without NoOp; each subtask carries the subgoal's `discrete_action.action`, its args
and `n_actions` = number of `plan.low_actions` with that subgoal's `high_idx`; its `end_objects` are
the object classes its args name (`subgoal_objects`).

When an annotation has m high_descs for k subgoals (m != k):
- m = k - 1 and two consecutive subgoals are identical (same action and args, e.g. the two
  SliceObject of pick_two_obj_and_place-*Sliced): the annotator described them in one sentence, so the
  last such pair becomes one subtask with their actions summed (`alfred_merged_repeated_subgoal`);
- m = k - 1 otherwise: the last subgoal gets a templated text ("slice the apple") (`alfred_padded_template`);
- m = k + 1: the trailing extra description is dropped (`alfred_dropped_extra_desc`);
- any other difference: the annotation is skipped.
A trajectory file that is not valid JSON or lacks the plan is skipped as one record (reported with its
file), so one corrupt file does not stop a 6,574-file read.

The splits carved from `train` (`dev-unseen`, `train-holdout`, `train-fit`: kg_schema.splits) are
read from the train folder, each trajectory going to one of them by its floor plan and id. Their
records carry the carved split's name (task uids differ from `train`'s).
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kg_schema.errors import BadInput
from kg_schema.graph import Dataset
from kg_schema.records import Subtask, TaskRecord
from kg_schema.splits import TRAIN, alfred_carved_split, alfred_floor_plan, alfred_split, in_split, source_split
from services.ingest.readers.common import (
    Malformed,
    display_path,
    limited,
    locate,
    non_empty_str,
)
from services.ingest.records import ReadReport

TRAJ_FILE = "traj_data.json"


def _traj_id(path: Path) -> str:
    return f"{path.parent.parent.name}/{path.parent.name}"

_TEMPLATES = {
    "GotoLocation": "go to the {0}",
    "PickupObject": "pick up the {0}",
    "PutObject": "put the {0} in the {1}",
    "CleanObject": "clean the {0}",
    "HeatObject": "heat the {0}",
    "CoolObject": "cool the {0}",
    "SliceObject": "slice the {0}",
    "ToggleObject": "turn on the {0}",
}


@dataclass(frozen=True)
class Subgoal:
    action: str
    args: tuple[str, ...]
    n_actions: int

    def template(self) -> str:
        try:
            return _TEMPLATES[self.action].format(*self.args)
        except (KeyError, IndexError):
            return " ".join((self.action, *self.args))


def subgoals(traj: Any) -> list[Subgoal]:
    """The non-NoOp subgoals of a trajectory, with their primitive-action counts."""
    plan = traj.get("plan") if isinstance(traj, dict) else None
    if not isinstance(plan, dict):
        raise Malformed("no plan")
    high, low = plan.get("high_pddl"), plan.get("low_actions")
    if not isinstance(high, list) or not isinstance(low, list):
        raise Malformed("plan lacks high_pddl or low_actions lists")
    try:
        per_subgoal = Counter(a["high_idx"] for a in low)
    except (KeyError, TypeError) as exc:
        raise Malformed("a low action has no high_idx") from exc
    out = []
    for h in high:
        try:
            action, args, idx = h["discrete_action"]["action"], h["discrete_action"]["args"], h["high_idx"]
        except (KeyError, TypeError) as exc:
            raise Malformed("a high_pddl entry lacks discrete_action.action/args or high_idx") from exc
        if not (isinstance(action, str) and isinstance(args, list) and all(isinstance(a, str) for a in args)):
            raise Malformed("a high_pddl discrete_action has the wrong types")
        if action != "NoOp":
            out.append(Subgoal(action, tuple(a.lower() for a in args), per_subgoal[idx]))
    if not out:
        raise Malformed("no subgoals besides NoOp")
    return out


def _merge_last_repeat(goals: list[Subgoal]) -> list[Subgoal] | None:
    for i in range(len(goals) - 2, -1, -1):
        a, b = goals[i], goals[i + 1]
        if (a.action, a.args) == (b.action, b.args):
            return [*goals[:i], Subgoal(a.action, a.args, a.n_actions + b.n_actions), *goals[i + 2:]]
    return None


def align(descs: list[str], goals: list[Subgoal]) -> tuple[list[tuple[str, Subgoal]], str | None]:
    """Pair descriptions with subgoals; the adjustment rule applied (None when aligned) or ValueError."""
    m, k = len(descs), len(goals)
    if m == k:
        return list(zip(descs, goals, strict=True)), None
    if m == k - 1:
        merged = _merge_last_repeat(goals)
        if merged is not None:
            return list(zip(descs, merged, strict=True)), "alfred_merged_repeated_subgoal"
        padded = [*zip(descs, goals[:-1], strict=True), (goals[-1].template(), goals[-1])]
        return padded, "alfred_padded_template"
    if m == k + 1:
        return list(zip(descs[:-1], goals, strict=True)), "alfred_dropped_extra_desc"
    raise ValueError(f"{m} high_descs for {k} subgoals")


def _annotations(traj: Any) -> list[Any]:
    try:
        anns = traj["turk_annotations"]["anns"]
    except (KeyError, TypeError) as exc:
        raise Malformed("no turk_annotations.anns") from exc
    if not isinstance(anns, list):
        raise Malformed("turk_annotations.anns is not a list")
    return anns


def subgoal_objects(args: tuple[str, ...] | None) -> tuple[str, ...]:
    """Where a subgoal ends, as object classes: the objects and receptacles its args name (a
    GotoLocation's place, a PutObject's object and receptacle), distinct and sorted."""
    return tuple(sorted({a.strip().lower() for a in args or () if a and a.strip()}))


def scene_of(traj_id: str) -> str | None:
    """ALFRED names a task folder `<task type>-<object>-<mrecep>-<receptacle>-<scene number>`."""
    number = traj_id.split("/", 1)[0].rsplit("-", 1)[-1]
    return f"FloorPlan{number}" if number.isdigit() else None


def _trajectory_tasks(traj: Any, traj_id: str, file: str, split: str,
                      report: ReadReport) -> Iterator[TaskRecord]:
    try:
        goals, anns = subgoals(traj), _annotations(traj)
    except Malformed as exc:
        report.records += 1
        report.skip(file, traj_id, str(exc))
        return
    task_type = traj.get("task_type") if isinstance(traj.get("task_type"), str) else None
    for j, ann in enumerate(anns):
        report.records += 1
        source_id = f"{traj_id}/ann{j}"
        descs = ann.get("high_descs") if isinstance(ann, dict) else None
        task_desc = ann.get("task_desc") if isinstance(ann, dict) else None
        if not isinstance(task_desc, str) or not task_desc.strip():
            report.skip(file, source_id, "task_desc missing or empty")
            continue
        if not isinstance(descs, list) or not descs or not all(non_empty_str(d) for d in descs):
            report.skip(file, source_id, "high_descs missing, empty or not a list of non-empty strings")
            continue
        try:
            pairs, rule = align([d.strip() for d in descs], goals)
        except ValueError as exc:
            report.skip(file, source_id, str(exc))
            continue
        if rule:
            report.count(rule)
        report.tasks += 1
        yield TaskRecord(
            dataset=Dataset.ALFRED, split=split, source_id=source_id, text=task_desc.strip(),
            subtasks=tuple(Subtask(text, g.action, g.args, g.n_actions, end_objects=subgoal_objects(g.args))
                           for text, g in pairs),
            file=file, task_type=task_type, scene=scene_of(traj_id))


def _split_dir(data_dir: Path, split: str) -> Path:
    return locate(data_dir, [f"alfred/json_2.1.0/{split}", f"json_2.1.0/{split}", split],
                  f"ALFRED split {split!r}")


def _trajectory_files(root: Path) -> list[Path]:
    if root.is_file():
        return [root]
    files = sorted(root.glob(f"*/*/{TRAJ_FILE}"))  # sorted: stable order across runs and machines
    if not files:
        raise BadInput(f"no */*/{TRAJ_FILE} under {root}")
    return files


def _records(files: list[Path], data_dir: Path, split: str, report: ReadReport) -> Iterator[TaskRecord]:
    for path in files:
        file = display_path(path, data_dir)
        traj_id = _traj_id(path)
        try:
            with open(path, "rb") as fh:
                traj = json.load(fh)
        except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
            report.records += 1
            report.skip(file, traj_id, f"not valid JSON: {exc}")
            continue
        if not isinstance(traj, dict):
            report.records += 1
            report.skip(file, traj_id, "not a JSON object")
            continue
        yield from _trajectory_tasks(traj, traj_id, file, split, report)


def read_alfred(data_dir: Path, split: str, limit: int | None = None,
                ) -> tuple[Iterator[TaskRecord], ReadReport]:
    """Tasks of one ALFRED split, lazily; the report is complete once the iterator is exhausted."""
    split = alfred_split(split)
    files = _trajectory_files(_split_dir(Path(data_dir), source_split(split)))
    if source_split(split) == TRAIN and split != TRAIN:
        files = [f for f in files if in_split(alfred_carved_split(_traj_id(f)),
                                              alfred_floor_plan(_traj_id(f).split("/", 1)[0]), split)]
    report = ReadReport(Dataset.ALFRED, split, files=[display_path(f, data_dir) for f in files])
    return limited(_records(files, Path(data_dir), split, report), limit), report
