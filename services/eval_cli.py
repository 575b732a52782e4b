"""`eventkg eval ...`: offline evaluations; each area adds its own subcommand here."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    from services.ingest.eval_cli import register_extraction
    from services.planner.eval_cli import register_plan

    p = sub.add_parser("eval", help="offline evaluations (subtask extraction, ...)")
    eval_sub = p.add_subparsers(dest="eval_command", required=True)
    register_extraction(eval_sub)
    register_plan(eval_sub)
    from evaluation.nav_cli import register_nav  # the lead moves this line into cli/ when merging
    register_nav(eval_sub)
