"""`eventkg report results`: docs/results.md from the runs its manifest names."""

from __future__ import annotations

import argparse
from pathlib import Path

from kg_schema.paths import PROJECT_ROOT

DEFAULT_MANIFEST = PROJECT_ROOT / "docs" / "results" / "runs.toml"
DEFAULT_PAGE = PROJECT_ROOT / "docs" / "results.md"


def _results(args: argparse.Namespace) -> int:
    from evaluation.results_report import REGENERATE, build, shown, stale

    if args.check:
        if stale(args.runs, args.out):
            print(f"{shown(args.out)} is stale: run `{REGENERATE}`")
            return 1
        print(f"{shown(args.out)} is up to date")
        return 0
    page = build(args.runs, args.out)
    args.out.write_text(page, encoding="utf-8")
    print(f"wrote {shown(args.out)}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    report = sub.add_parser("report", help="write the docs pages generated from recorded runs")
    report_sub = report.add_subparsers(dest="report_command", required=True)
    rs = report_sub.add_parser("results", help="docs/results.md: one table per benchmark from the runs' JSON")
    rs.add_argument("--runs", type=Path, default=DEFAULT_MANIFEST,
                    help="the manifest (TOML, [[run]] entries; the run JSON files sit beside it)")
    rs.add_argument("--out", type=Path, default=DEFAULT_PAGE, help="the page to write")
    rs.add_argument("--check", action="store_true",
                    help="write nothing; exit 1 when the page differs from what the manifest gives")
    rs.set_defaults(handler=_results)
