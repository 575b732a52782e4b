"""R2R reader: one task per route instruction; subtasks extracted from the paragraph.

File: `<data_dir>/r2r/R2R_<split>.json` (`data_dir` may also be the `r2r/` folder or the file itself).
Splits: `train`, `val_seen`, ...; ALFRED spellings are mapped (`valid_seen` -> `val_seen`,
`valid_unseen` -> `val_unseen`).

Each `instructions[i]` of a path gives one TaskRecord, source_id `<path_id>_<i>`:
- subtasks: the paragraph split by the extractor (rule-based by default, `kg_schema.instructions`);
- n_actions: the path's len(path)-1 edges spread over the subtasks (`distribute_edges`), since the
  extractor does not know which viewpoints a sub-instruction covers;
- the coarse task, derived from where the instruction ends (`goal_task`): the last "stop / wait /
  stand <at|in|near|in front of|...> <place>" phrase gives "go to <place>"; without one, the last
  subtask that is more than a bare "stop"/"wait there".
A path record lacking `path_id`, `path`, `scan` or `instructions` is skipped as one record; an
instruction that is not a non-empty string is skipped on its own. A file that is not valid JSON
raises BadInput naming it.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from kg_schema.errors import BadInput
from kg_schema.graph import Dataset
from kg_schema.instructions import Extractor, RuleExtractor
from kg_schema.records import Subtask, TaskRecord
from kg_schema.splits import source_split, vln_items_of, vln_split
from services.ingest.readers.common import (
    Malformed,
    display_path,
    limited,
    load_json,
    locate,
    non_empty_str,
    record_label,
    str_list,
)
from services.ingest.records import ReadReport

# A sub-instruction that only says to stop: it covers no path edge.
_BARE_STOP = re.compile(
    r"^(?:(?:and|then)\s+)*(?:stop|wait|halt|pause|stay|remain|stand still)"
    r"(?:\s+(?:here|there|right there|now|and wait|and wait there))?$", re.I)

_STOP_VERB = r"(?:stop|wait|stand|halt|pause|remain|stay|end up|finish)"
_RELATION = (r"in front of|next to|close to|on top of|at the foot of|at|in|on|near|by|beside|inside|"
             r"outside|under|underneath|beneath|before|between|behind|across from|opposite|against|to|into")
_GOAL = re.compile(
    rf"\b{_STOP_VERB}\b(?:\s+(?:right|just|directly|immediately|once|still|there|here|somewhere))*"
    rf"\s+(?:{_RELATION})(?:\s+of)?\s+(?P<place>.+)$", re.I)
# Where the place phrase ends (after its first word): a clause that is no longer part of the landmark.
_PLACE_END = re.compile(
    r"(?<=\S)\s*(?:,|\b(?:and|then|so|until|once|when|while|where|facing|which|that|as)\b).*$", re.I)
_MAX_PLACE_WORDS = 12


def distribute_edges(n_edges: int, texts: list[str]) -> list[int]:
    """Spread a path's edges over its subtasks: bare stops get none, the others an even share
    (the first ones take the remainder). Sums to n_edges whenever there is a subtask."""
    if not texts:
        return []
    moving = [i for i, t in enumerate(texts) if not _BARE_STOP.match(t.strip())] or list(range(len(texts)))
    share, extra = divmod(max(n_edges, 0), len(moving))
    counts = [0] * len(texts)
    for rank, i in enumerate(moving):
        counts[i] = share + (1 if rank < extra else 0)
    return counts


def _clean(text: str) -> str:
    return " ".join(text.lower().strip(" .,;:!?").split())


def goal_task(paragraph: str, subtasks: list[str]) -> str:
    """The coarse task of a route instruction: where it ends (see the module docstring)."""
    for text in reversed(subtasks):
        match = _GOAL.search(text)
        if match:
            place = _PLACE_END.sub("", match.group("place")).split()[:_MAX_PLACE_WORDS]
            if place and place[0].lower() not in {"there", "here"}:
                return "go to " + _clean(" ".join(place))
    for text in reversed(subtasks):
        if not _BARE_STOP.match(text.strip()):
            return _clean(re.sub(r"^(?:(?:and|then)\s+)+", "", text.strip(), flags=re.I))
    return _clean(paragraph)


def route_subtasks(paragraph: str, path: list[str], extractor: Extractor) -> tuple[Subtask, ...]:
    texts = [t for t in (s.strip() for s in extractor.split(paragraph)) if t]
    edges = distribute_edges(len(path) - 1, texts)
    return tuple(Subtask(text=t, n_actions=n) for t, n in zip(texts, edges, strict=True))


def path_fields(item: Any, id_key: str) -> tuple[str, list[str], str]:
    """(id, path, scan) of a path record; Malformed says what is wrong."""
    if not isinstance(item, dict):
        raise Malformed("not a JSON object")
    record_id = item.get(id_key)
    if not isinstance(record_id, (int, str)) or isinstance(record_id, bool) or str(record_id) == "":
        raise Malformed(f"no {id_key}")
    if not str_list(item.get("path")):
        raise Malformed("path missing or not a non-empty list of viewpoint ids")
    if not non_empty_str(item.get("scan")):
        raise Malformed("scan missing or empty")
    return str(record_id), item["path"], item["scan"]


def list_field(item: dict[str, Any], key: str) -> list[Any]:
    value = item.get(key)
    if not isinstance(value, list):
        raise Malformed(f"{key} missing or not a list")
    return value


def load_items(file: Path, split: str | None = None) -> list[Any]:
    """The path records of a file; with `split`, only those of that split when it is carved from train."""
    items = load_json(file)
    if not isinstance(items, list):
        raise BadInput(f"{file} does not hold a JSON list of path records")
    return items if split is None else vln_items_of(items, split)


def _records(items: list[Any], file: str, split: str, extractor: Extractor,
             report: ReadReport) -> Iterator[TaskRecord]:
    for n, item in enumerate(items):
        try:
            path_id, path, scan = path_fields(item, "path_id")
            paragraphs = list_field(item, "instructions")
        except Malformed as exc:
            report.records += 1
            report.skip(file, record_label(item, "path_id", n), str(exc))
            continue
        for i, paragraph in enumerate(paragraphs):
            report.records += 1
            source_id = f"{path_id}_{i}"
            if not non_empty_str(paragraph):
                report.skip(file, source_id, "instruction is not a non-empty string")
                continue
            subtasks = route_subtasks(paragraph, path, extractor)
            if not subtasks:
                report.skip(file, source_id, "no sub-instruction extracted")
                continue
            report.tasks += 1
            yield TaskRecord(
                dataset=Dataset.R2R, split=split, source_id=source_id,
                text=goal_task(paragraph, [s.text for s in subtasks]), subtasks=subtasks,
                file=file, scan=scan, path=tuple(path))


def read_r2r(data_dir: Path, split: str, limit: int | None = None, extractor: Extractor | None = None,
             ) -> tuple[Iterator[TaskRecord], ReadReport]:
    """Tasks of one R2R split, lazily; the report is complete once the iterator is exhausted."""
    split = vln_split(split)
    source = source_split(split)
    path = locate(Path(data_dir), [f"r2r/R2R_{source}.json", f"R2R_{source}.json"], f"R2R split {source!r}")
    items = load_items(path, split)
    file = display_path(path, data_dir)
    report = ReadReport(Dataset.R2R, split, files=[file])
    return limited(_records(items, file, split, extractor or RuleExtractor(), report), limit), report
