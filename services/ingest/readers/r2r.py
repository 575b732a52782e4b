"""R2R reader: one task per route instruction; subtasks extracted from the paragraph.

File: `<data_dir>/r2r/R2R_<split>.json` (`data_dir` may also be the `r2r/` folder or the file itself).
Splits: `train`, `val_seen`, ...; ALFRED spellings are mapped (`valid_seen` -> `val_seen`,
`valid_unseen` -> `val_unseen`).

Each `instructions[i]` of a path gives one TaskRecord, source_id `<path_id>_<i>`:
- subtasks: the paragraph split by the extractor (rule-based by default, `kg_schema.instructions`);
- n_actions: the path's len(path)-1 edges spread over the subtasks (`kg_schema.alignment`), since
  the extractor does not know which viewpoints a sub-instruction covers;
- end_objects: the object names REVERIE's boxes annotate at the viewpoint where that share of edges
  ends (`kg_schema.viewpoint_objects`; a viewpoint without boxes gives none). Without a
  `reverie/BBox` folder beside the data they are unknown, counted in `end_objects_unknown`;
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

from kg_schema.alignment import BARE_STOP, edge_counts, spans
from kg_schema.errors import BadInput
from kg_schema.graph import Dataset
from kg_schema.instructions import Extractor, RuleExtractor
from kg_schema.records import Subtask, TaskRecord
from kg_schema.splits import source_split, vln_items_of, vln_split
from kg_schema.viewpoint_objects import BBOX_DIR, object_names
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
        if not BARE_STOP.match(text.strip()):
            return _clean(re.sub(r"^(?:(?:and|then)\s+)+", "", text.strip(), flags=re.I))
    return _clean(paragraph)


class EndObjects:
    """The object names at a scan's viewpoints, read from a BBox folder once per viewpoint."""

    def __init__(self, bbox_dir: Path) -> None:
        self.bbox_dir = bbox_dir
        self._names: dict[tuple[str, str], tuple[str, ...]] = {}

    def at(self, scan: str, viewpoint: str) -> tuple[str, ...]:
        key = (scan, viewpoint)
        found = self._names.get(key)
        if found is None:
            found = self._names[key] = object_names(self.bbox_dir, scan, viewpoint)
        return found


def end_objects_of(data_dir: Path) -> EndObjects | None:
    """The BBox folder of a data root (or of the root above a dataset folder); None without one."""
    for root in (Path(data_dir), Path(data_dir).parent):
        if (root / BBOX_DIR).is_dir():
            return EndObjects(root / BBOX_DIR)
    return None


def route_subtasks(paragraph: str, path: list[str], extractor: Extractor, scan: str = "",
                   ends: EndObjects | None = None) -> tuple[Subtask, ...]:
    texts = [t for t in (s.strip() for s in extractor.split(paragraph)) if t]
    edges = edge_counts(texts, len(path) - 1)
    last = [end for _, end in spans(edges)]
    return tuple(Subtask(text=t, n_actions=n, end_objects=ends.at(scan, path[e]) if ends else None)
                 for t, n, e in zip(texts, edges, last, strict=True))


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


def _records(items: list[Any], file: str, split: str, extractor: Extractor, report: ReadReport,
             ends: EndObjects | None) -> Iterator[TaskRecord]:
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
            subtasks = route_subtasks(paragraph, path, extractor, scan, ends)
            if not subtasks:
                report.skip(file, source_id, "no sub-instruction extracted")
                continue
            report.tasks += 1
            if ends is None:
                report.count("end_objects_unknown")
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
    ends = end_objects_of(data_dir)
    return limited(_records(items, file, split, extractor or RuleExtractor(), report, ends), limit), report
