"""R2R / REVERIE splits for navigation: every instruction as a `NavEpisode`, and what the agent takes
from the train split (D_avg, for the backtracking window W; the heuristic's moves per clause).

One reader for `eval nav`, `eval calibration` and `train action-model`: a record that cannot be read
is reported as `<file>: record <id>: <reason>` and never silently dropped.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from kg_schema.errors import BadInput
from kg_schema.instructions import RuleExtractor
from services.agent.environments.mp3d_graph import Mp3dGraphEnvironment, NavEpisode
from services.ingest.readers.common import vln_split


def split_file(data_dir: Path, dataset: str, split: str) -> Path:
    split = vln_split(split)
    name = "r2r/R2R" if dataset == "r2r" else "reverie/REVERIE"
    path = Path(data_dir) / f"{name}_{split}.json"
    if not path.is_file():
        raise BadInput(f"no {dataset} split {split!r}: {path} does not exist")
    return path


def read_episodes(data_dir: Path, dataset: str, split: str) -> tuple[list[NavEpisode], list[str]]:
    """Every instruction of the split as a NavEpisode, and one error line per record that cannot be read."""
    path = split_file(data_dir, dataset, split)
    try:
        items = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise BadInput(f"{path} is not valid JSON: {exc}") from exc
    if not isinstance(items, list):
        raise BadInput(f"{path} does not hold a JSON list of path records")
    file = str(path)
    id_key = "path_id" if dataset == "r2r" else "id"
    episodes: list[NavEpisode] = []
    errors: list[str] = []
    seen: set[str] = set()
    for n, item in enumerate(items):
        label = str(item.get(id_key, f"#{n}")) if isinstance(item, dict) else f"#{n}"
        try:
            found = _episodes_of(item, dataset, id_key, file)
        except KeyError as exc:
            errors.append(f"{file}: record {label}: malformed (missing key {exc})")
            continue
        except (TypeError, ValueError) as exc:
            errors.append(f"{file}: record {label}: malformed ({exc})")
            continue
        if any(ep.instr_id in seen for ep in found):
            # A repeated id would be scored twice and written twice to the official result file.
            errors.append(f"{file}: record {label}: its id repeats an earlier record's (the first is kept)")
            continue
        seen.update(ep.instr_id for ep in found)
        episodes.extend(found)
    return episodes, errors


def _episodes_of(item: Any, dataset: str, id_key: str, file: str) -> list[NavEpisode]:
    if not isinstance(item, dict):
        raise TypeError("not a JSON object")
    record_id = item[id_key]
    scan, path, heading = item["scan"], item["path"], float(item["heading"])
    if not isinstance(scan, str) or not scan:
        raise ValueError("scan is not a non-empty string")
    if not isinstance(path, list) or not path or not all(isinstance(v, str) for v in path):
        raise ValueError("path is not a non-empty list of viewpoint ids")
    if not math.isfinite(heading):
        raise ValueError("heading is not finite")
    instructions = item["instructions"]
    if not isinstance(instructions, list) or not instructions:
        raise ValueError("instructions is not a non-empty list")
    obj_id = str(item["objId"]) if dataset == "reverie" else None
    out = []
    for i, text in enumerate(instructions):
        if not isinstance(text, str) or not text.strip():
            raise ValueError(f"instruction {i} is not a non-empty string")
        out.append(NavEpisode(dataset=dataset, instr_id=f"{record_id}_{i}", scan=scan, path=tuple(path),
                              heading=heading, instruction=" ".join(text.split()), obj_id=obj_id, file=file))
    return out


@dataclass(frozen=True)
class TrainPriors:
    d_avg: float              # mean path edges per extracted subtask (the graph's STEP n_actions)
    moves_per_clause: float   # mean path edges per extracted clause of the instruction the agent follows
    skipped: tuple[str, ...]  # the split's records that could not be read, one line each

    def as_dict(self) -> dict[str, float]:
        return {"d_avg": self.d_avg, "moves_per_clause": self.moves_per_clause}


@lru_cache(maxsize=8)
def train_priors(data_dir: Path, dataset: str, split: str = "train") -> TrainPriors:
    """D_avg = mean path edges per extracted subtask, as the graph's STEP n_actions hold it (the
    project's reader); moves_per_clause = mean path edges per extracted clause of the instruction
    the agent follows (R2R: the route paragraph, the same as D_avg; REVERIE: the coarse goal)."""
    from services.ingest.readers.r2r import read_r2r
    from services.ingest.readers.reverie import read_reverie

    reader = read_r2r if dataset == "r2r" else read_reverie
    tasks, report = reader(Path(data_dir), split)
    subtasks = edges = 0
    for task in tasks:
        subtasks += len(task.subtasks)
        edges += sum(int(s.n_actions or 0) for s in task.subtasks)
    if subtasks == 0:
        raise BadInput(f"no {dataset} {split} subtasks under {data_dir} to measure D_avg")
    d_avg = edges / subtasks
    if dataset == "r2r":
        return TrainPriors(d_avg, d_avg, tuple(report.skipped))
    extractor = RuleExtractor()
    episodes, errors = read_episodes(Path(data_dir), dataset, split)
    clauses = goal_edges = 0
    for ep in episodes:
        clauses += max(1, len(extractor.split(ep.instruction)))
        goal_edges += len(ep.path) - 1
    return TrainPriors(d_avg, goal_edges / max(1, clauses), tuple(report.skipped) + tuple(errors))


def runnable_episodes(episodes: Iterable[NavEpisode], env: Mp3dGraphEnvironment, errors: list[str],
                      limit: int | None = None) -> list[NavEpisode]:
    """The first `limit` episodes the environment can run and score; each one it cannot goes to
    `errors` as `<file>: <instr_id>: <reason>`. Checked before any runs, so a bad one is reported once."""
    runnable: list[NavEpisode] = []
    for ep in episodes:
        if limit is not None and len(runnable) >= limit:
            break
        try:
            env.check(ep)
        except BadInput as exc:
            errors.append(str(exc))
            continue
        runnable.append(ep)
    return runnable
