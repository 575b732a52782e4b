"""`eventkg eval extraction`: score the sub-instruction splitter against FGR2R's human splits."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _run(args: argparse.Namespace) -> int:
    from services.ingest.eval_extraction import evaluate

    result = evaluate(args.fgr2r, args.extractor)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    base, parts = result["baseline"], result["parts"]
    print(f"extraction ({result['extractor']}) on {result['instructions']} instructions of {result['file']}")
    print(f"  precision {result['precision']:.4f}  recall {result['recall']:.4f}  f1 {result['f1']:.4f}")
    for name, part in parts.items():  # type: ignore[attr-defined]
        print(f"  {name:8s} precision {part['precision']:.4f}  recall {part['recall']:.4f}  "
              f"f1 {part['f1']:.4f}  ({part['instructions']} instructions)")
    print(f"  baseline (punctuation) precision {base['precision']:.4f}  recall {base['recall']:.4f}  "  # type: ignore[index]
          f"f1 {base['f1']:.4f}")  # type: ignore[index]
    for line in result["skipped"]:  # type: ignore[attr-defined]
        print(f"  skipped {line}")
    return 0


def register_extraction(eval_sub: argparse._SubParsersAction) -> None:
    p = eval_sub.add_parser("extraction", help="boundary precision/recall/F1 of subtask extraction vs FGR2R")
    p.add_argument("--fgr2r", required=True, type=Path,
                   help="FGR2R file with human splits, e.g. ../shared/data/fgr2r/FGR2R_val_seen.json")
    p.add_argument("--extractor", choices=["rule", "punct"], default="rule", help="splitter to score")
    p.add_argument("--json", action="store_true", help="print the scores as JSON")
    p.set_defaults(handler=_run)


register = register_extraction
