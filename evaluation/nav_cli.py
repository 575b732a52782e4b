"""`eventkg eval nav`: argparse wiring of evaluation.nav."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from kg_schema.paths import DEFAULT_DATA_DIR


def _run(args: argparse.Namespace) -> int:
    from evaluation.nav import NavEvalOptions, format_table, run_nav_evaluation

    opts = NavEvalOptions(data_dir=args.data, dataset=args.dataset, split=args.split, mode=args.mode,
                          policy=args.policy, model=args.model, backtrack=args.backtrack, limit=args.limit,
                          kg_url=args.kg_url, planner_url=args.planner_url, max_moves=args.max_moves, k=args.k,
                          seed=args.seed, train_split=args.train_split, progress=not args.quiet,
                          baselines=not args.no_baselines)
    result = run_nav_evaluation(opts, trajectories=args.trajectories)
    print(json.dumps(result, indent=2) if args.json else format_table(result))
    return 0


def register_nav(eval_sub: argparse._SubParsersAction) -> None:
    p = eval_sub.add_parser("nav", help="R2R/REVERIE navigation on the Matterport3D graphs (agent + baselines)")
    p.add_argument("--data", type=Path, default=DEFAULT_DATA_DIR,
                   help="data root holding r2r/, reverie/ (with BBox/) and mp3d/connectivity/")
    p.add_argument("--dataset", required=True, choices=["r2r", "reverie"])
    p.add_argument("--split", required=True, help="split to evaluate, e.g. val_seen")
    p.add_argument("--mode", default="base", choices=["base", "planD", "planS", "planF"],
                   help="base: no planner (the whole instruction is the one subtask); plan*: the planner service")
    p.add_argument("--policy", default="kg", choices=["kg", "llm"], help="the planner's policy (plan modes)")
    p.add_argument("--model", default="heuristic", help="the action model: heuristic")
    p.add_argument("--backtrack", action="store_true", help="enable the backtracking controller's priority 2")
    p.add_argument("--limit", type=int, help="at most this many instructions")
    p.add_argument("--kg-url", help="kg_api URL: take D_avg (for W) from its /v1/stats instead of the train split")
    p.add_argument("--planner-url", help="planner service URL (default EVENTKG_PLANNER_URL, http://127.0.0.1:8300)")
    p.add_argument("--max-moves", type=int, help="moves per episode (default EVENTKG_MAX_MOVES, 15)")
    p.add_argument("--k", type=int, default=5, help="similar subtasks the planner retrieves per step")
    p.add_argument("--seed", type=int, default=0, help="seed of the random baseline")
    p.add_argument("--train-split", default="train", help="split D_avg and the heuristic's prior are measured on")
    p.add_argument("--no-baselines", action="store_true", help="skip the shortest/random/stop rows")
    p.add_argument("--trajectories", type=Path,
                   help="write the agent's trajectories here, in the R2R/REVERIE result format "
                   "([{instr_id, trajectory: [[viewpoint, heading, elevation], ...]}]) for the official scripts")
    p.add_argument("--quiet", action="store_true", help="no progress bar (it goes to stderr)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(handler=_run)
