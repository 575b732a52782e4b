"""R2R / REVERIE splits for navigation: every instruction as a `NavEpisode`, and the ones the
environment can run.

One reader for `eval nav`, `eval calibration` and `train action-model`: a record that cannot be read
is reported as `<file>: record <id>: <reason>` and never silently dropped. (What the agent takes from
the train split, D_avg and the moves per clause, is measured with ingest's reader: evaluation.nav_priors.)
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from kg_schema.errors import BadInput
from kg_schema.splits import source_split, vln_items_of, vln_split
from services.agent.environments.mp3d_graph import Mp3dGraphEnvironment, NavEpisode


def split_file(data_dir: Path, dataset: str, split: str) -> Path:
    """The file a split is read from (the train file for the splits carved from it)."""
    split = vln_split(split)
    name = "r2r/R2R" if dataset == "r2r" else "reverie/REVERIE"
    path = Path(data_dir) / f"{name}_{source_split(split)}.json"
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
    items = vln_items_of(items, vln_split(split))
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
