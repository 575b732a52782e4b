"""`eventkg eval plan`: offline ALFRED plan accuracy and subgoal-replay episodes (see eval_plan)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from kg_schema.paths import DEFAULT_DATA_DIR


def _run(args: argparse.Namespace) -> int:
    import asyncio

    from services.planner.eval_plan import EvalOptions, run_evaluation
    from services.planner.schemas import PlanMode
    from services.planner.settings import get_settings

    settings = get_settings()
    opts = EvalOptions(alfred_dir=args.alfred, split=args.split, policy=args.policy, mode=PlanMode(args.mode),
                       backtrack=args.backtrack, limit=args.limit, kg_url=args.kg_url or settings.kg_api_url,
                       k=args.k, use_scene=args.scene, train_split=args.train_split, train_limit=args.train_limit,
                       concurrency=args.concurrency, progress=not args.quiet,
                       oracle_grounding=args.oracle_grounding, graph_weight=args.graph_weight)
    result = asyncio.run(run_evaluation(opts, settings))
    print(json.dumps(result, indent=2) if args.json else _table(result))
    return 0


def _table(r: dict[str, Any]) -> str:
    rp = r["replay"]
    return (f"{r['split']} {r['policy']} {r['mode']}{' +backtrack' if r['backtrack'] else ''}"
            f"{' +scene' if r['scene_priors'] else ''}: {r['episodes']} episodes\n"
            f"  hlp_accuracy {r['hlp_accuracy']:.4f}  interaction_accuracy {r['interaction_accuracy']:.4f}  "
            f"next_subtask_accuracy {r['next_subtask_accuracy']:.4f}\n"
            f"  replay ({rp['environment'][0]}): SR {rp['sr']:.4f} GC {rp['gc']:.4f} "
            f"PLWSR {rp['plwsr']:.4f} PLWGC {rp['plwgc']:.4f} replans {rp['replans']}\n"
            f"  {r['seconds']} s")


def register_plan(eval_sub: argparse._SubParsersAction) -> None:
    from services.planner.eval_baselines import NEAREST_GOAL, ORACLE_MODE_PLAN

    p = eval_sub.add_parser("plan", help="ALFRED plan accuracy from the goal alone (HLP) and replay episodes")
    p.add_argument("--alfred", type=Path, default=DEFAULT_DATA_DIR,
                   help="data root (or ALFRED folder) holding json_2.1.0/<split>")
    p.add_argument("--split", required=True, help="split to evaluate, e.g. valid_seen")
    p.add_argument("--train-split", default="train", help="split the kg policy's plan model learns from")
    p.add_argument("--train-limit", type=int, help="at most this many train annotations for the plan model")
    p.add_argument("--policy", default="kg", choices=["kg", "llm", NEAREST_GOAL, ORACLE_MODE_PLAN],
                   help=f"planner policy; baselines: {NEAREST_GOAL} (copy the most similar train goal's plan), "
                   f"{ORACLE_MODE_PLAN} (ORACLE: the gold pddl_params, then their most common train plan)")
    p.add_argument("--graph-weight", type=float, default=0.2,
                   help="ablation: weight w of the retrieved L in the kg policy's score (1-w) P_model + w P_graph")
    p.add_argument("--oracle-grounding", action="store_true",
                   help="ORACLE ablation: the kg policy gets the gold pddl_params instead of reading the goal")
    p.add_argument("--mode", default="planS", choices=["planD", "planS", "planF"])
    p.add_argument("--backtrack", action="store_true", help="replay episodes with the backtracking controller")
    p.add_argument("--scene", action="store_true",
                   help="give the planner the scene id (scene.floor_plan) for scene-conditioned priors")
    p.add_argument("--limit", type=int, help="at most this many annotations")
    p.add_argument("--k", type=int, default=5, help="similar subtasks retrieved per step")
    p.add_argument("--kg-url", help="knowledge service URL (default EVENTKG_KG_API_URL)")
    p.add_argument("--concurrency", type=int, default=16, help="episodes planned at once")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(handler=_run)
