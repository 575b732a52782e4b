"""FGR2R reader: R2R instructions with human sub-instruction splits (the extraction reference).

File: `<data_dir>/fgr2r/FGR2R_<split>.json` (only `val_seen` is public here; `valid_seen` accepted).
`new_instructions` is a string holding a Python-literal list (instruction -> sub-instructions -> tokens);
its tokens are lower-cased and lemmatised ("using" -> "use"), so they are aligned back to the words of
the raw instruction (`human_boundaries`) to recover the original text of each sub-instruction.
`chunk_view[i][j] = [start, end]` are 1-based path indices of sub-instruction j: end - start edges.

`read_fgr2r` yields R2R TaskRecords (dataset R2R, source_id `<path_id>_<i>` as in the R2R reader) whose
subtasks are the human ones, with n_actions from chunk_view when it lists one span per recovered
sub-instruction (else the R2R reader's even spread). An instruction without a sub-instruction list
(one val_seen path has 4 instructions but 3 lists) is skipped and reported.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass
from difflib import SequenceMatcher
from pathlib import Path
from typing import Any

from kg_schema.alignment import edge_counts
from kg_schema.graph import Dataset
from kg_schema.instructions import word_spans, words
from kg_schema.records import Subtask, TaskRecord
from kg_schema.splits import vln_split
from services.ingest.readers.common import (
    Malformed,
    display_path,
    limited,
    locate,
    non_empty_str,
    record_label,
)
from services.ingest.readers.r2r import goal_task, list_field, load_items, path_fields
from services.ingest.records import ReadReport


@dataclass(frozen=True)
class HumanSplit:
    path_id: str
    index: int                                   # position in the path's `instructions`
    instruction: str
    sub_tokens: tuple[tuple[str, ...], ...]      # FGR2R tokens per sub-instruction
    chunk_view: tuple[tuple[int, int], ...] | None
    path: tuple[str, ...]
    scan: str

    @property
    def source_id(self) -> str:
        return f"{self.path_id}_{self.index}"


def _position_map(ref: list[str], raw: list[str]) -> list[int]:
    """For each position 0..len(ref) in the reference tokens, the matching position in the raw words."""
    if len(ref) == len(raw):  # the common case (99%): lemmatisation keeps one token per word
        return list(range(len(ref) + 1))
    mapping = [0] * (len(ref) + 1)
    for _tag, i1, i2, j1, j2 in SequenceMatcher(None, ref, raw, autojunk=False).get_opcodes():
        for k in range(i1, i2 + 1):
            mapping[k] = j1 + min(k - i1, j2 - j1)
    return mapping


def human_boundaries(instruction: str, sub_tokens: tuple[tuple[str, ...], ...]) -> list[int]:
    """Word positions (into `words(instruction)`) where a human sub-instruction starts, first excluded."""
    raw = words(instruction)
    ref = [t.lower() for sub in sub_tokens for t in sub]
    mapping = _position_map(ref, raw)
    cuts, n = [], 0
    for sub in sub_tokens[:-1]:
        n += len(sub)
        cuts.append(mapping[n])
    return sorted({c for c in cuts if 0 < c < len(raw)})


def _sub_token_lists(item: dict[str, Any]) -> list[list[list[str]]]:
    """`new_instructions` parsed: per instruction, per sub-instruction, its tokens."""
    try:
        parsed = ast.literal_eval(item["new_instructions"])
    except (KeyError, ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        parsed = None
    if not (isinstance(parsed, list) and all(
            isinstance(sub, list) and all(isinstance(tok, list) and all(isinstance(t, str) for t in tok)
                                          for tok in sub) for sub in parsed)):
        raise Malformed("new_instructions is not a literal list of sub-instruction token lists")
    return parsed


def _parse_item(item: Any, report: ReadReport, file: str, n: int) -> Iterator[HumanSplit]:
    try:
        path_id, path, scan = path_fields(item, "path_id")
        instructions = list_field(item, "instructions")
        parsed = _sub_token_lists(item)
    except Malformed as exc:
        report.records += 1
        report.skip(file, record_label(item, "path_id", n), str(exc))
        return
    views = item.get("chunk_view")
    for i, instruction in enumerate(instructions):
        report.records += 1
        if not non_empty_str(instruction):
            report.skip(file, f"{path_id}_{i}", "instruction is not a non-empty string")
            continue
        if i >= len(parsed) or not parsed[i]:
            report.skip(file, f"{path_id}_{i}", "no human sub-instructions for this instruction")
            continue
        view = None
        try:
            if isinstance(views, list) and i < len(views):
                view = tuple((int(s), int(e)) for s, e in views[i])
        except (TypeError, ValueError):
            view = None
        yield HumanSplit(path_id, i, instruction, tuple(tuple(s) for s in parsed[i]), view, tuple(path), scan)


def load_human_splits(path: Path, data_dir: Path | None = None) -> tuple[list[HumanSplit], ReadReport]:
    """Every instruction of an FGR2R file with its human split (BadInput if the file is unusable)."""
    items = load_items(path)
    file = display_path(path, data_dir or path)
    report = ReadReport(Dataset.R2R, path.stem.removeprefix("FGR2R_"), files=[file])
    splits = [s for n, item in enumerate(items) for s in _parse_item(item, report, file, n)]
    report.tasks = len(splits)
    return splits, report


def human_subtasks(split: HumanSplit) -> tuple[Subtask, ...]:
    spans = word_spans(split.instruction)
    starts = [0, *human_boundaries(split.instruction, split.sub_tokens)]
    ends = [*starts[1:], len(spans)]
    texts = [split.instruction[spans[a][0]:spans[b - 1][1]]
             for a, b in zip(starts, ends, strict=True) if b > a]
    view = split.chunk_view
    if view is not None and len(view) == len(texts) and all(e >= s for s, e in view):
        edges = [e - s for s, e in view]
    else:
        edges = edge_counts(texts, len(split.path) - 1)
    return tuple(Subtask(text=t, n_actions=n) for t, n in zip(texts, edges, strict=True))


def read_fgr2r(data_dir: Path, split: str = "val_seen", limit: int | None = None,
               ) -> tuple[Iterator[TaskRecord], ReadReport]:
    """R2R tasks with human subtasks; the report is complete once the iterator is exhausted."""
    split = vln_split(split)
    path = locate(Path(data_dir), [f"fgr2r/FGR2R_{split}.json", f"FGR2R_{split}.json"],
                  f"FGR2R split {split!r}")
    splits, report = load_human_splits(path, Path(data_dir))
    report.split, report.tasks = split, 0

    def records() -> Iterator[TaskRecord]:
        for s in splits:
            subtasks = human_subtasks(s)
            if not subtasks:
                report.skip(report.files[0], s.source_id, "instruction has no words")
                continue
            report.tasks += 1
            yield TaskRecord(dataset=Dataset.R2R, split=split, source_id=s.source_id,
                             text=goal_task(s.instruction, [t.text for t in subtasks]), subtasks=subtasks,
                             file=report.files[0], scan=s.scan, path=s.path)

    return limited(records(), limit), report
