"""What every reader shares: locating input files, loading JSON, the limit (split names: kg_schema.splits)."""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from kg_schema.errors import BadInput
from kg_schema.records import TaskRecord


def locate(data_dir: Path, candidates: list[str], what: str) -> Path:
    """`data_dir` itself if it is a file, else the first existing `data_dir/<candidate>`."""
    data_dir = Path(data_dir)
    if data_dir.is_file():
        return data_dir
    if not data_dir.is_dir():
        raise BadInput(f"data directory {data_dir} does not exist")
    for rel in candidates:
        if (data_dir / rel).exists():
            return data_dir / rel
    raise BadInput(f"no {what} in {data_dir}: expected {data_dir / candidates[0]}")


def load_json(path: Path) -> Any:
    try:
        with open(path, "rb") as fh:
            return json.load(fh)
    except FileNotFoundError as exc:
        raise BadInput(f"{path} does not exist") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise BadInput(f"{path} is not valid JSON: {exc}") from exc
    except OSError as exc:
        raise BadInput(f"{path} cannot be read: {exc}") from exc


def display_path(path: Path, data_dir: Path) -> str:
    """Provenance shown in records and reports: relative to the data root when below it."""
    if not Path(data_dir).is_dir():  # a single file was given: show it as given
        return str(path)
    try:
        return str(Path(path).resolve().relative_to(Path(data_dir).resolve()))
    except ValueError:
        return str(path)


def limited(records: Iterator[TaskRecord], limit: int | None) -> Iterator[TaskRecord]:
    if limit is not None and limit < 0:
        raise BadInput(f"limit must be >= 0, got {limit}")
    return records if limit is None else itertools.islice(records, limit)


class Malformed(ValueError):
    """A source record lacks a key or has the wrong type; the message is the reason reported."""


def record_label(item: Any, id_key: str, position: int) -> str:
    """How a skipped record is named: its id when it has one, else its position (`#3`)."""
    if isinstance(item, dict) and isinstance(item.get(id_key), (int, str)):
        return str(item[id_key])
    return f"#{position}"


def non_empty_str(value: object) -> bool:
    return isinstance(value, str) and bool(value.strip())


def str_list(value: object, *, allow_empty: bool = False) -> bool:
    return isinstance(value, list) and (allow_empty or bool(value)) and all(isinstance(v, str) for v in value)
