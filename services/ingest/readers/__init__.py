"""Dataset readers: source files -> TaskRecords (one coarse task and its ordered subtasks).

Every reader has the same shape,
`read_<name>(data_dir, split, limit=None[, extractor]) -> (Iterator[TaskRecord], ReadReport)`:
input paths are checked eagerly (a missing file or directory raises `BadInput` naming it), records
are produced lazily, and the report (records seen, tasks produced, skipped records with file, id and
reason, adjustment counts) is complete once the iterator is exhausted. `data_dir` is the data root
holding `alfred/`, `r2r/`, `reverie/`, `fgr2r/` (as /work/shared/data), or the dataset's own folder or
file. Split names: ALFRED uses `valid_*`, R2R/REVERIE/FGR2R `val_*`; each accepts the other spelling.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from kg_schema.errors import BadInput
from kg_schema.graph import Dataset
from kg_schema.instructions import Extractor
from kg_schema.records import TaskRecord
from services.ingest.readers.alfred import read_alfred
from services.ingest.readers.fgr2r import read_fgr2r
from services.ingest.readers.r2r import read_r2r
from services.ingest.readers.reverie import read_reverie
from services.ingest.records import ReadReport

ReadResult = tuple[Iterator[TaskRecord], ReadReport]

__all__ = ["ReadResult", "read_alfred", "read_all", "read_dataset", "read_fgr2r", "read_r2r", "read_reverie"]


def read_dataset(dataset: Dataset | str, data_dir: Path, split: str, limit: int | None = None,
                 extractor: Extractor | None = None) -> ReadResult:
    """Read one split of a dataset; `extractor` splits R2R/REVERIE paragraphs (default: rule-based)."""
    try:
        dataset = Dataset(dataset)
    except ValueError as exc:
        raise BadInput(f"unknown dataset {dataset!r}; choose one of {[d.value for d in Dataset]}") from exc
    if dataset is Dataset.ALFRED:
        return read_alfred(data_dir, split, limit)
    if dataset is Dataset.R2R:
        return read_r2r(data_dir, split, limit, extractor)
    return read_reverie(data_dir, split, limit, extractor)


def read_all(dataset: Dataset | str, data_dir: Path, split: str, limit: int | None = None,
             extractor: Extractor | None = None) -> tuple[list[TaskRecord], ReadReport]:
    """`read_dataset` drained into a list (the report is then complete)."""
    records, report = read_dataset(dataset, data_dir, split, limit, extractor)
    return list(records), report
