"""Where the goal-only plans go wrong: the first divergence from the gold subgoals, by task type and step.

    eventkg eval plan --split train-holdout --train-split train-fit --kg-url URL --plans plans.jsonl
    python scripts/plan_errors.py plans.jsonl [--json]

(or the files `scripts/tune_plan.py --plans DIR` writes). The kinds are defined in
`evaluation/plan_errors.py`; docs/evaluation.md has the table.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from evaluation.plan_errors import breakdown, format_breakdown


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
    args = p.parse_args()
    if not args.plans.is_file():
        raise SystemExit(f"{args.plans}: no such file")
    result = breakdown(read_rows(args.plans))
    print(json.dumps(result, indent=2) if args.json else format_breakdown(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
