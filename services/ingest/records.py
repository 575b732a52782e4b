"""What readers produce and the loader consumes: one coarse task and its ordered subtasks."""

from __future__ import annotations

from dataclasses import dataclass, field

from kg_schema.graph import Dataset


@dataclass(frozen=True)
class Subtask:
    text: str
    action: str | None = None          # ALFRED: high_pddl discrete_action.action
    args: tuple[str, ...] | None = None  # ALFRED: discrete_action.args (lower-cased)
    n_actions: int | None = None       # primitive actions (ALFRED low_actions) or path edges (R2R/REVERIE)


@dataclass(frozen=True)
class TaskRecord:
    dataset: Dataset
    split: str
    source_id: str                     # unique within dataset+split, stable across runs
    text: str                          # the coarse task
    subtasks: tuple[Subtask, ...]
    file: str = ""                     # provenance: the file it came from
    scan: str | None = None            # R2R/REVERIE Matterport3D scan
    task_type: str | None = None       # ALFRED task type
    path: tuple[str, ...] | None = None  # R2R/REVERIE viewpoint path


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
