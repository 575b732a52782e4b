"""Where the goal-only plans go wrong: the first divergence from the gold subgoals, by task type and step.

    eventkg eval plan --split train-holdout --train-split train-fit --kg-url URL --plans plans.jsonl
    python scripts/plan_errors.py plans.jsonl [--json]
    python scripts/plan_errors.py plans.jsonl --against base.jsonl   # plans won and lost against base

(or the files `scripts/tune_plan.py --plans DIR` writes). The kinds are defined in
`evaluation/plan_errors.py`; docs/evaluation.md has the table.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from evaluation.plan_errors import breakdown, format_breakdown, won_lost


def read_rows(path: Path) -> list[dict]:
    rows = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            if not isinstance(row.get("gold"), list) or not isinstance(row.get("predicted"), list):
                raise ValueError("no gold/predicted lists")
        except (ValueError, AttributeError) as exc:
            raise SystemExit(f"{path}: line {n} is not a plans record ({exc})") from None
        rows.append(row)
    return rows


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("plans", type=Path, help="a plans file (JSON lines) written by eval plan --plans")
    p.add_argument("--json", action="store_true", help="print the counts as JSON")
    p.add_argument("--against", type=Path, metavar="BASE",
                   help="instead: the plans made exact (won) and broken (lost) against BASE, the same episodes")
    args = p.parse_args()
    for path in (args.plans, args.against):
        if path is not None and not path.is_file():
            raise SystemExit(f"{path}: no such file")
    if args.against is not None:
        try:
            diff = won_lost(read_rows(args.against), read_rows(args.plans))
        except ValueError as exc:
            raise SystemExit(f"{args.plans} against {args.against}: {exc}") from None
        print(json.dumps(diff, indent=2) if args.json else
              f"exact {diff['exact_base']} -> {diff['exact']} of {diff['episodes']}: "
              f"won {diff['won']}, lost {diff['lost']}\nwon: {' '.join(diff['won_uids'])}\n"
              f"lost: {' '.join(diff['lost_uids'])}")
        return 0
    result = breakdown(read_rows(args.plans))
    print(json.dumps(result, indent=2) if args.json else format_breakdown(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
