"""REVERIE reader: one task per coarse goal instruction; subtasks from a detailed route paragraph.

File: `<data_dir>/reverie/REVERIE_<split>.json` (`data_dir` may also be the `reverie/` folder or the
file). Splits as for R2R (`valid_seen` -> `val_seen`, `valid_unseen` -> `val_unseen`).

`instructions` (coarse goals, 1-9 per record) and `instructions_l` (route paragraphs, 3-4 per record) do
not align one to one: measured on train, `instructions_l` is exactly the R2R instruction list of the
same path_id for all 4,150 records, i.e. independent human descriptions of the same route, while only
2,417 records have as many goals as paragraphs. Rule: goal `instructions[i]` is paired with route
paragraph `instructions_l[i % L]` (L = len(instructions_l)), so every goal is used once and paragraphs
are reused in order when goals outnumber them (`reverie_route_reused`); paragraphs left without a goal
are counted in `reverie_route_unused`. Each TaskRecord: source_id `<id>_<i>`, text = the goal, subtasks =
the paired paragraph split by the extractor, n_actions and end_objects from the path as in the R2R reader.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

from kg_schema.graph import Dataset
from kg_schema.instructions import Extractor, RuleExtractor
from kg_schema.records import TaskRecord
from kg_schema.splits import source_split, vln_split
from services.ingest.readers.common import (
    Malformed,
    display_path,
    limited,
    locate,
    non_empty_str,
    record_label,
)
from services.ingest.readers.r2r import (
    EndObjects,
    end_objects_of,
    list_field,
    load_items,
    path_fields,
    route_subtasks,
)
from services.ingest.records import ReadReport


def _records(items: list[Any], file: str, split: str, extractor: Extractor, report: ReadReport,
             ends: EndObjects | None) -> Iterator[TaskRecord]:
    for n, item in enumerate(items):
        try:
            record_id, path, scan = path_fields(item, "id")
            goals, routes = list_field(item, "instructions"), list_field(item, "instructions_l")
            if not routes or not all(non_empty_str(r) for r in routes):
                raise Malformed("instructions_l is empty or holds an empty or non-string paragraph")
        except Malformed as exc:
            report.records += 1
            report.skip(file, record_label(item, "id", n), str(exc))
            continue
        for _ in range(len(goals), len(routes)):
            report.count("reverie_route_unused")
        for i, goal in enumerate(goals):
            report.records += 1
            source_id = f"{record_id}_{i}"
            if not non_empty_str(goal):
                report.skip(file, source_id, "instruction is not a non-empty string")
                continue
            if i >= len(routes):
                report.count("reverie_route_reused")
            subtasks = route_subtasks(routes[i % len(routes)], path, extractor, scan, ends)
            if not subtasks:
                report.skip(file, source_id, "no sub-instruction extracted")
                continue
            report.tasks += 1
            if ends is None:
                report.count("end_objects_unknown")
            yield TaskRecord(dataset=Dataset.REVERIE, split=split, source_id=source_id, text=goal.strip(),
                             subtasks=subtasks, file=file, scan=scan, path=tuple(path))


def read_reverie(data_dir: Path, split: str, limit: int | None = None, extractor: Extractor | None = None,
                 ) -> tuple[Iterator[TaskRecord], ReadReport]:
    """Tasks of one REVERIE split, lazily; the report is complete once the iterator is exhausted."""
    split = vln_split(split)
    source = source_split(split)
    path = locate(Path(data_dir), [f"reverie/REVERIE_{source}.json", f"REVERIE_{source}.json"],
                  f"REVERIE split {source!r}")
    items = load_items(path, split)
    file = display_path(path, data_dir)
    report = ReadReport(Dataset.REVERIE, split, files=[file])
    ends = end_objects_of(data_dir)
    return limited(_records(items, file, split, extractor or RuleExtractor(), report, ends), limit), report
