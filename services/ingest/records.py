"""What one read of a dataset reports besides its records (kg_schema.records): counts, skips, adjustments."""

from __future__ import annotations

from dataclasses import dataclass, field

from kg_schema.graph import Dataset


@dataclass
class ReadReport:
    """Counts of one read: what was read, what was skipped and why (never silently dropped)."""

    dataset: Dataset
    split: str
    files: list[str] = field(default_factory=list)
    records: int = 0                   # source records seen (ALFRED annotations, R2R instructions, ...)
    tasks: int = 0                     # tasks produced
    skipped: list[str] = field(default_factory=list)       # "file: id: reason" per malformed record
    adjusted: dict[str, int] = field(default_factory=dict)  # rule name -> count (e.g. misaligned ALFRED)

    def skip(self, file: str, record_id: str, reason: str) -> None:
        self.skipped.append(f"{file}: {record_id}: {reason}")

    def count(self, rule: str) -> None:
        self.adjusted[rule] = self.adjusted.get(rule, 0) + 1
