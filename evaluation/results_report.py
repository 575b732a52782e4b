"""docs/results.md from the runs it names: one table per benchmark, each cell a metric read from a
run's JSON output, each cell linked to the command that produced it.

The manifest (TOML, `docs/results/runs.toml`) is a list of `[[run]]` entries, one per table cell:

    [[run]]
    benchmark = "ALFRED: goal-only plan accuracy (HLP, %)"   # the table, in manifest order
    row = "kg planS, similar-task retrieval on"              # the row, in manifest order
    column = "dev-unseen"                                    # dev-unseen | train-holdout | seen
    metric = "hlp_accuracy"                                  # dotted key path into the run's JSON
    file = "alfred-plan-dev-unseen.json"                     # the run's `--json` output, beside the manifest
    command = "eventkg eval plan --split dev-unseen ..."     # what produced the file
    note = "optional text shown under the table"
    spread = "hlp_ci95"                                      # optional: dotted path of a +- figure
    # seeds = ["a.json", "b.json", "c.json"]                 # instead of `file`: mean +- sample std, with n

A fraction in [0, 1] (a JSON number written with a decimal point) is shown as a percentage with one
decimal; other numbers as they are (floats to two decimals). Bad input is a `BadInput` naming the
manifest and the entry, never a traceback.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kg_schema.errors import BadInput

COLUMNS = ("dev-unseen", "train-holdout", "seen")
COLUMN_MEANINGS = {
    "dev-unseen": "held-out environments (ALFRED floor plans, Matterport3D scans that train-fit never shows), "
                  "models built from train-fit",
    "train-holdout": "held-out records in seen environments, models built from train-fit",
    "seen": "the benchmarks' valid_seen / val_seen, models built from train",
}
REQUIRED = ("benchmark", "row", "column", "metric", "command")
OPTIONAL = ("file", "seeds", "note", "spread")
REGENERATE = "eventkg report results"
MISSING = "-"


@dataclass(frozen=True)
class Run:
    """One manifest entry: where a cell's figure comes from."""

    number: int            # 1-based position in the manifest, for messages
    benchmark: str
    row: str
    column: str
    metric: str
    files: tuple[str, ...]  # one file, or the seeds averaged
    averaged: bool          # given as `seeds`
    command: str
    note: str | None
    spread: str | None

    def where(self, manifest: Path) -> str:
        return f"{shown(manifest)}: run {self.number} ({self.benchmark} / {self.row} / {self.column})"


def shown(path: Path) -> str:
    """A path as short as it can be said: relative to the working folder when inside it."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _text(entry: dict[str, Any], key: str, where: str) -> str:
    value = entry[key]
    if not isinstance(value, str) or not value.strip():
        raise BadInput(f"{where}: `{key}` must be a non-empty string")
    return value.strip()


def load_manifest(path: Path) -> list[Run]:
    """The manifest's entries, checked: keys, columns, a file or seeds, no cell given twice."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BadInput(f"{shown(path)}: no such manifest") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise BadInput(f"{shown(path)}: not a readable TOML manifest: {exc}") from None
    unknown = set(data) - {"run"}
    if unknown:
        raise BadInput(f"{shown(path)}: unknown top-level key {sorted(unknown)[0]!r} (entries are [[run]] tables)")
    entries = data.get("run", [])
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise BadInput(f"{shown(path)}: `run` must be a list of [[run]] tables")
    runs: list[Run] = []
    cells: dict[tuple[str, str, str], int] = {}
    for number, entry in enumerate(entries, start=1):
        run = _run(entry, number, path)
        cell = (run.benchmark, run.row, run.column)
        if cell in cells:
            raise BadInput(f"{run.where(path)}: the same cell as run {cells[cell]}")
        cells[cell] = number
        runs.append(run)
    return runs


def _run(entry: dict[str, Any], number: int, path: Path) -> Run:
    where = f"{shown(path)}: run {number}"
    for key in REQUIRED:
        if key not in entry:
            raise BadInput(f"{where}: missing key `{key}`")
    where = f"{where} ({entry['benchmark']} / {entry['row']} / {entry['column']})"
    unknown = sorted(set(entry) - set(REQUIRED) - set(OPTIONAL))
    if unknown:
        raise BadInput(f"{where}: unknown key `{unknown[0]}` (keys: {', '.join(REQUIRED + OPTIONAL)})")
    column = _text(entry, "column", where)
    if column not in COLUMNS:
        raise BadInput(f"{where}: column {column!r} is not one of {', '.join(COLUMNS)}")
    if ("file" in entry) == ("seeds" in entry):
        raise BadInput(f"{where}: give either `file` or `seeds`")
    if "seeds" in entry:
        seeds = entry["seeds"]
        if not isinstance(seeds, list) or not seeds or not all(isinstance(s, str) and s.strip() for s in seeds):
            raise BadInput(f"{where}: `seeds` must be a non-empty list of file names")
        if "spread" in entry:
            raise BadInput(f"{where}: `spread` and `seeds` exclude each other (seeds give their own spread)")
        files = tuple(s.strip() for s in seeds)
    else:
        files = (_text(entry, "file", where),)
    return Run(number=number, benchmark=_text(entry, "benchmark", where), row=_text(entry, "row", where),
               column=column, metric=_text(entry, "metric", where), files=files, averaged="seeds" in entry,
               command=_text(entry, "command", where),
               note=_text(entry, "note", where) if "note" in entry else None,
               spread=_text(entry, "spread", where) if "spread" in entry else None)


# --- reading the runs ---

def _read_json(run: Run, name: str, folder: Path, manifest: Path) -> Any:
    path = folder / name
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BadInput(f"{run.where(manifest)}: missing file {shown(path)}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise BadInput(f"{run.where(manifest)}: {shown(path)} is not readable JSON: {exc}") from None


def _number_at(document: Any, dotted: str, run: Run, name: str, manifest: Path) -> float | int:
    """The number at a dotted key path (`replay.sr`; a list index is a number: `levels.0.qps`)."""
    value = document
    for i, key in enumerate(dotted.split(".")):
        if isinstance(value, dict) and key in value:
            value = value[key]
        elif isinstance(value, list) and key.isdigit() and int(key) < len(value):
            value = value[int(key)]
        else:
            at = ".".join(dotted.split(".")[: i + 1])
            raise BadInput(f"{run.where(manifest)}: {name} has no key path {dotted!r} (missing at {at!r})")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise BadInput(f"{run.where(manifest)}: {name}: {dotted!r} is {value!r}, not a number")
    return value


@dataclass(frozen=True)
class Figure:
    """What a cell shows: a value, an optional +- and how many runs it averages."""

    values: tuple[float | int, ...]
    spread: float | None = None

    def text(self) -> str:
        percent = all(isinstance(v, float) and 0.0 <= v <= 1.0 for v in self.values)
        scale = 100.0 if percent else 1.0
        if len(self.values) == 1:
            main = _format(self.values[0], percent)
            return main if self.spread is None else f"{main} ± {_format_spread(self.spread * scale, percent)}"
        mean = statistics.fmean(self.values)
        std = statistics.stdev(self.values)
        return (f"{_format(mean, percent)} ± {_format_spread(std * scale, percent)} "
                f"(n={len(self.values)})")


def _format(value: float | int, percent: bool) -> str:
    if percent:
        return f"{100.0 * value:.1f}"
    if isinstance(value, int):
        return str(value)
    return f"{value:.2f}"


def _format_spread(value: float, percent: bool) -> str:
    return f"{value:.1f}" if percent else f"{value:.2f}"


def figure(run: Run, folder: Path, manifest: Path) -> Figure:
    """The cell's figure, read from its run's JSON (or the mean over its seeds')."""
    values = []
    spread = None
    for name in run.files:
        document = _read_json(run, name, folder, manifest)
        values.append(_number_at(document, run.metric, run, name, manifest))
        if run.spread is not None:
            spread = float(_number_at(document, run.spread, run, name, manifest))
    return Figure(tuple(values), spread)


# --- the page ---

def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _code(text: str) -> str:
    fence = "``" if "`" in text else "`"
    pad = " " if fence == "``" else ""
    return f"{fence}{pad}{text}{pad}{fence}"


def _header(manifest: Path, out: Path) -> list[str]:
    source = os.path.relpath(manifest, out.parent)
    lines = [
        "# Results",
        "",
        f"Generated by `{REGENERATE}` from [{source}]({source}) and the run outputs beside it:",
        "do not edit this page; add or change a run there and regenerate (`--check` says whether this page is",
        "stale). Each table is one benchmark; each cell links to the command that produced it.",
        "",
        "| column | what it measures |",
        "|---|---|",
    ]
    lines += [f"| {name} | {COLUMN_MEANINGS[name]} |" for name in COLUMNS]
    lines += ["", "The splits are described in [evaluation.md](evaluation.md#splits). A cell with \"-\" has no",
              "run yet; \"a ± b (n=3)\" is the mean and sample standard deviation over n runs (seeds)."]
    return lines


def render(runs: Sequence[Run], manifest: Path, out: Path) -> str:
    """The page, as text: a header, then one table per benchmark with its notes and commands."""
    folder = manifest.parent
    lines = _header(manifest, out)
    if not runs:
        lines += ["", "No runs are recorded yet: the manifest has no `[[run]]` entries."]
        return "\n".join(lines) + "\n"
    benchmarks = list(dict.fromkeys(r.benchmark for r in runs))
    for t, benchmark in enumerate(benchmarks, start=1):
        mine = [r for r in runs if r.benchmark == benchmark]
        rows = list(dict.fromkeys(r.row for r in mine))
        by_cell = {(r.row, r.column): (n, r) for n, r in enumerate(mine, start=1)}
        lines += ["", f"## {benchmark}", "", "| | " + " | ".join(COLUMNS) + " |",
                  "|---|" + "---|" * len(COLUMNS)]
        for row in rows:
            cells = []
            for column in COLUMNS:
                if (row, column) not in by_cell:
                    cells.append(MISSING)
                    continue
                n, run = by_cell[(row, column)]
                cells.append(f"{figure(run, folder, manifest).text()} [[{n}]](#cmd-{t}-{n})")
            lines.append(f"| {_cell(row)} | " + " | ".join(cells) + " |")
        notes = list(dict.fromkeys(r.note for r in mine if r.note))
        if notes:
            lines += ["", *notes]
        lines += ["", "Commands:", ""]
        for n, run in enumerate(mine, start=1):
            sources = ", ".join(f"[{name}]({os.path.relpath(folder / name, out.parent)})" for name in run.files)
            what = f"mean over {len(run.files)} runs: {sources}" if run.averaged else f"of {sources}"
            anchor = f'<a id="cmd-{t}-{n}"></a>'
            lines.append(f"{n}. {anchor}{_code(run.command)} ({run.column}, `{run.metric}` {what})")
    return "\n".join(lines) + "\n"


def build(manifest: Path, out: Path) -> str:
    """The page the manifest gives."""
    return render(load_manifest(manifest), manifest, out)


def stale(manifest: Path, out: Path) -> bool:
    """Whether the committed page differs from what the manifest gives (a missing page is stale)."""
    page = build(manifest, out)
    try:
        return out.read_text(encoding="utf-8") != page
    except FileNotFoundError:
        return True
