"""`eventkg eval extraction|plan`: offline evaluations on real data (package `evaluation`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from kg_schema.paths import DEFAULT_DATA_DIR


def _extraction(args: argparse.Namespace) -> int:
    from evaluation.extraction import evaluate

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


def _plan(args: argparse.Namespace) -> int:
    import asyncio

    from evaluation.plan import EvalOptions, run_evaluation
    from services.planner.schemas import PlanMode
    from services.planner.settings import get_settings

    settings = get_settings()
    opts = EvalOptions(alfred_dir=args.alfred, split=args.split, policy=args.policy, mode=PlanMode(args.mode),
                       backtrack=args.backtrack, limit=args.limit, kg_url=args.kg_url or settings.kg_api_url,
                       k=args.k, use_scene=args.scene, train_split=args.train_split, train_limit=args.train_limit,
                       concurrency=args.concurrency, progress=not args.quiet,
                       oracle_grounding=args.oracle_grounding, graph_weight=args.graph_weight,
                       chain_weight=args.chain_weight, chain_k=args.chain_k)
    result = asyncio.run(run_evaluation(opts, settings))
    print(json.dumps(result, indent=2) if args.json else _plan_table(result))
    return 0


def _plan_table(r: dict[str, Any]) -> str:
    rp = r["replay"]
    return (f"{r['split']} {r['policy']} {r['mode']}{' +backtrack' if r['backtrack'] else ''}"
            f"{' +scene' if r['scene_priors'] else ''}: {r['episodes']} episodes\n"
            f"  hlp_accuracy {r['hlp_accuracy']:.4f}  interaction_accuracy {r['interaction_accuracy']:.4f}  "
            f"next_subtask_accuracy {r['next_subtask_accuracy']:.4f}\n"
            f"  replay ({rp['environment'][0]}): SR {rp['sr']:.4f} GC {rp['gc']:.4f} "
            f"PLWSR {rp['plwsr']:.4f} PLWGC {rp['plwgc']:.4f} replans {rp['replans']}\n"
            f"  {r['seconds']} s")


def register(sub: argparse._SubParsersAction) -> None:
    from evaluation.plan_baselines import NEAREST_GOAL, ORACLE_MODE_PLAN
    from services.planner.settings import CHAIN_K, CHAIN_WEIGHT, GRAPH_WEIGHT

    p = sub.add_parser("eval", help="offline evaluations (subtask extraction, ALFRED plans)")
    evals = p.add_subparsers(dest="eval_command", required=True)

    ex = evals.add_parser("extraction", help="boundary precision/recall/F1 of subtask extraction vs FGR2R")
    ex.add_argument("--fgr2r", required=True, type=Path,
                    help="FGR2R file with human splits, e.g. ../shared/data/fgr2r/FGR2R_val_seen.json")
    ex.add_argument("--extractor", choices=["rule", "punct"], default="rule", help="splitter to score")
    ex.add_argument("--json", action="store_true", help="print the scores as JSON")
    ex.set_defaults(handler=_extraction)

    pl = evals.add_parser("plan", help="ALFRED plan accuracy from the goal alone (HLP) and replay episodes")
    pl.add_argument("--alfred", type=Path, default=DEFAULT_DATA_DIR,
                    help="data root (or ALFRED folder) holding json_2.1.0/<split>")
    pl.add_argument("--split", required=True, help="split to evaluate, e.g. valid_seen")
    pl.add_argument("--train-split", default="train", help="split the kg policy's plan model learns from")
    pl.add_argument("--train-limit", type=int, help="at most this many train annotations for the plan model")
    pl.add_argument("--policy", default="kg", choices=["kg", "llm", NEAREST_GOAL, ORACLE_MODE_PLAN],
                    help=f"planner policy; baselines: {NEAREST_GOAL} (copy the most similar train goal's plan), "
                    f"{ORACLE_MODE_PLAN} (ORACLE: the gold pddl_params, then their most common train plan)")
    pl.add_argument("--graph-weight", type=float, default=GRAPH_WEIGHT,
                    help="ablation: weight w of the retrieved successors L in the kg policy's score "
                    "(1-w-v) P_model + w P_graph + v P_chains")
    pl.add_argument("--chain-weight", type=float, default=CHAIN_WEIGHT,
                    help="ablation: weight v of the similar train tasks' chains (kNN plan transfer); "
                    "--graph-weight 0 --chain-weight 0 is the planner with retrieval off")
    pl.add_argument("--chain-k", type=int, default=CHAIN_K, help="similar train tasks whose chains vote")
    pl.add_argument("--oracle-grounding", action="store_true",
                    help="ORACLE ablation: the kg policy gets the gold pddl_params instead of reading the goal")
    pl.add_argument("--mode", default="planS", choices=["planD", "planS", "planF"])
    pl.add_argument("--backtrack", action="store_true", help="replay episodes with the backtracking controller")
    pl.add_argument("--scene", action="store_true",
                    help="give the planner the scene id (scene.floor_plan) for scene-conditioned priors")
    pl.add_argument("--limit", type=int, help="at most this many annotations")
    pl.add_argument("--k", type=int, default=5, help="similar subtasks retrieved per step")
    pl.add_argument("--kg-url", help="knowledge service URL (default EVENTKG_KG_API_URL)")
    pl.add_argument("--concurrency", type=int, default=16, help="episodes planned at once")
    pl.add_argument("--quiet", action="store_true", help="no progress bars")
    pl.add_argument("--json", action="store_true", help="print the result as JSON")
    pl.set_defaults(handler=_plan)
