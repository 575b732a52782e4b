"""`eventkg eval extraction|plan|nav`: evaluations on real data (package `evaluation`)."""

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


def _grounding(args: argparse.Namespace) -> int:
    from evaluation.grounding import evaluate_grounding

    r = evaluate_grounding(args.alfred, args.split, args.train_split, args.scene, args.limit)
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    fields = "  ".join(f"{name} {share:.4f}" for name, share in r["fields"].items())
    rate = r["named_source_train_hit_rate"]
    print(f"{r['split']} grounding ({r['goals']} goals, priors from {r['train_split']}"
          f"{', scene' if r['scene_priors'] else ''}) vs {r['gold']}\n"
          f"  all five right {r['all_right']:.4f}  {fields}\n"
          f"  named source: {r['named_source_share']:.4f} of goals; train hit rate "
          f"{'-' if rate is None else f'{rate:.4f}'} ({r['named_source_train_goals']} train goals)")
    return 0


def _plan(args: argparse.Namespace) -> int:
    import asyncio

    from evaluation.plan import EvalOptions, run_evaluation
    from services.agent.environments.alfred_replay import SignalNoise
    from services.planner.schemas import PlanMode
    from services.planner.settings import get_settings

    settings = get_settings()
    s_flip, r_std = args.signal_noise
    opts = EvalOptions(alfred_dir=args.alfred, split=args.split, policy=args.policy, mode=PlanMode(args.mode),
                       backtrack=args.backtrack, limit=args.limit, kg_url=args.kg_url or settings.kg_api_url,
                       k=args.k, use_scene=args.scene, train_split=args.train_split, train_limit=args.train_limit,
                       concurrency=args.concurrency, progress=not args.quiet,
                       oracle_grounding=args.oracle_grounding, graph_weight=args.graph_weight,
                       signal_noise=SignalNoise(s_flip, r_std), signal_seed=args.signal_seed,
                       named_source=not args.no_named_source, source_every_fetch=args.source_every_fetch,
                       chain_weight=args.chain_weight, chain_k=args.chain_k, goal_k=args.goal_k,
                       scene_k=args.scene_k, scene_vote=args.scene_vote, scene_share=args.scene_share,
                       plans=args.plans)
    result = asyncio.run(run_evaluation(opts, settings))
    print(json.dumps(result, indent=2) if args.json else _plan_table(result))
    return 0


def _signal_noise(text: str) -> tuple[float, float]:
    """`S_FLIP,R_STD`, e.g. `0.02,0.1`."""
    try:
        s_flip, r_std = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected S_FLIP,R_STD (two numbers), got {text!r}") from None
    if not 0.0 <= s_flip <= 1.0 or r_std < 0.0:
        raise argparse.ArgumentTypeError(f"need 0 <= S_FLIP <= 1 and R_STD >= 0, got {text!r}")
    return s_flip, r_std


def _thresholds(text: str) -> tuple[float, ...]:
    """`X1,X2,...`, e.g. `0.25,0.25,0.25,0.6`."""
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not all(0.0 <= x <= 1.0 for x in values):
        raise argparse.ArgumentTypeError(f"every threshold must be in [0, 1], got {text!r}")
    return values


def _plan_table(r: dict[str, Any]) -> str:
    rp = r["replay"]
    return (f"{r['split']} {r['policy']} {r['mode']}{' +backtrack' if r['backtrack'] else ''}"
            f"{' +scene' if r['scene_priors'] else ''}: {r['episodes']} episodes "
            f"(plan model from {r['train_split']})\n"
            f"  hlp_accuracy {r['hlp_accuracy']:.4f}  interaction_accuracy {r['interaction_accuracy']:.4f}  "
            f"next_subtask_accuracy {r['next_subtask_accuracy']:.4f}  (gold: {r['hlp_gold']})\n"
            f"  vs the aligned subtask list ({r['hlp_gold_differs']} episodes differ): "
            f"hlp {r['hlp_accuracy_aligned']:.4f}  interaction {r['interaction_accuracy_aligned']:.4f}\n"
            f"  replay ({rp['environment'][0]}), signal {rp['signal']}: SR {rp['sr']:.4f} "
            f"strict SR {rp['strict_sr']:.4f} GC {rp['gc']:.4f} "
            f"PLWSR {rp['plwsr']:.4f} PLWGC {rp['plwgc']:.4f} replans {rp['replans']}\n"
            f"    SR: {rp['sr_definition']}\n"
            f"    strict SR: {rp['strict_sr_definition']}\n"
            f"  {r['seconds']} s")


def _nav(args: argparse.Namespace) -> int:
    from evaluation.nav import NavEvalOptions, format_table, run_nav_evaluation

    opts = NavEvalOptions(data_dir=args.data, dataset=args.dataset, split=args.split, mode=args.mode,
                          policy=args.policy, model=args.model, threshold=args.threshold, backtrack=args.backtrack,
                          limit=args.limit,
                          kg_url=args.kg_url, planner_url=args.planner_url, max_moves=args.max_moves, k=args.k,
                          seed=args.seed, train_split=args.train_split, progress=not args.quiet,
                          baselines=not args.no_baselines, walk_back_in_budget=not args.free_walk_back,
                          audit=args.audit, retry=args.retry, restore_heading=args.restore_heading,
                          least_sure_below=args.least_sure_below,
                          done_needs_target=args.done_needs_target, ensemble_r=args.ensemble_r,
                          ensemble_s=args.ensemble_s, backtrack_max_step=args.backtrack_max_step,
                          max_backtracks=args.max_backtracks, backtrack_rule=args.backtrack_rule,
                          threshold_by_move=args.threshold_by_move, rewind=args.rewind,
                          oracle_r=args.oracle_r, oracle_flip=args.oracle_flip, r_reading=args.r_reading)
    result = run_nav_evaluation(opts, trajectories=args.trajectories, audit_moves=args.audit_moves,
                                episodes_file=args.episodes)
    print(json.dumps(result, indent=2) if args.json else format_table(result))
    return 0


def _calibration(args: argparse.Namespace) -> int:
    from evaluation.nav_calibration import calibrate

    result = calibrate(args.model, args.data, args.dataset, args.split, args.limit, args.seed, args.fgr2r)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{result['dataset']} {result['split']}: {result['instructions']} instructions, units: {result['units']}")
    for key in ("expert_action_acc", "s_fires_at_end", "s_fires_before_end", "r_auc_expert_vs_random",
                "r_mean_expert", "r_mean_random", "own_off_course", "r_auc_own_on_vs_off", "r_mean_own_on",
                "r_mean_own_off"):
        value = result[key]
        print(f"  {key:<24}{'-' if value is None else f'{value:.3f}'}")
    if result["errors"]:
        print(f"{result['errors']} records skipped:")
        for line in result["error_samples"]:
            print(f"  {line}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="evaluations (subtask extraction, ALFRED plans and goal grounding, "
                       "R2R/REVERIE navigation)")
    evals = p.add_subparsers(dest="eval_command", required=True)
    _add_extraction(evals)
    _add_plan(evals)
    _add_grounding(evals)
    _add_nav(evals)
    _add_calibration(evals)


def _add_extraction(evals: argparse._SubParsersAction) -> None:
    """`eval extraction`."""
    ex = evals.add_parser("extraction", help="boundary precision/recall/F1 of subtask extraction vs FGR2R")
    ex.add_argument("--fgr2r", required=True, type=Path,
                    help="FGR2R file with human splits, e.g. ../shared/data/fgr2r/FGR2R_val_seen.json")
    ex.add_argument("--extractor", choices=["rule", "punct"], default="rule", help="splitter to score")
    ex.add_argument("--json", action="store_true", help="print the scores as JSON")
    ex.set_defaults(handler=_extraction)


def _add_plan(evals: argparse._SubParsersAction) -> None:
    """`eval plan`."""
    from evaluation.plan_baselines import NEAREST_GOAL, ORACLE_MODE_PLAN
    from services.planner.settings import (
        CHAIN_K,
        CHAIN_WEIGHT,
        GOAL_K,
        GRAPH_WEIGHT,
        SCENE_K,
        SCENE_SHARE,
        SCENE_VOTE,
        SOURCE_EVERY_FETCH,
    )

    pl = evals.add_parser("plan", help="ALFRED plan accuracy from the goal alone (HLP) and replay episodes")
    pl.add_argument("--alfred", type=Path, default=DEFAULT_DATA_DIR,
                    help="data root (or ALFRED folder) holding json_2.1.0/<split>")
    pl.add_argument("--split", required=True,
                    help="split to evaluate, e.g. valid_seen, or train-holdout (a fixed 1/20 of train, for tuning)")
    pl.add_argument("--train-split", default="train",
                    help="split the kg policy's plan model learns from (must not overlap --split: "
                    "train-fit for --split train-holdout)")
    pl.add_argument("--train-limit", type=int, help="at most this many train annotations for the plan model")
    pl.add_argument("--policy", default="kg", choices=["kg", "llm", NEAREST_GOAL, ORACLE_MODE_PLAN],
                    help=f"planner policy; baselines: {NEAREST_GOAL} (copy the most similar train goal's plan), "
                    f"{ORACLE_MODE_PLAN} (ORACLE: the gold pddl_params, then their most common train plan)")
    pl.add_argument("--graph-weight", type=float, default=GRAPH_WEIGHT,
                    help="ablation: weight w of the retrieved successors L in the kg policy's score "
                    "(1-w-v) P_model + w P_graph + v P_chains")
    pl.add_argument("--chain-weight", type=float, default=CHAIN_WEIGHT,
                    help="ablation: weight v of the similar train tasks' chains (kNN plan transfer); "
                    "--graph-weight 0 --chain-weight 0 --goal-k 0 is the planner with retrieval off")
    pl.add_argument("--chain-k", type=int, default=CHAIN_K,
                    help="similar train tasks retrieved with their chains (for --goal-k and the chain vote)")
    pl.add_argument("--goal-k", type=int, default=GOAL_K,
                    help="ablation: the similar train tasks of the goal's type whose subgoal args read the "
                    "goal's ambiguous words and unsaid roles (0: off)")
    pl.add_argument("--scene-k", type=int, default=SCENE_K,
                    help="without --scene: the likeliest train scenes (from the goal's classes and, with --goal-k, "
                    "the similar tasks' scenes) whose location priors are mixed (0: off)")
    pl.add_argument("--scene-vote", type=float, default=SCENE_VOTE,
                    help="weight of the similar tasks' scenes against the goal's classes in that guess")
    pl.add_argument("--scene-share", type=float, default=SCENE_SHARE,
                    help="share of the location prior the guessed scenes' priors take (the rest: scene-free)")
    pl.add_argument("--oracle-grounding", action="store_true",
                    help="ORACLE ablation: the kg policy gets the gold pddl_params instead of reading the goal")
    pl.add_argument("--no-named-source", action="store_true",
                    help="ablation: the kg policy ignores a source the goal names (\"the pillow from the sofa\")")
    pl.add_argument("--source-every-fetch", action=argparse.BooleanOptionalAction, default=SOURCE_EVERY_FETCH,
                    help="the kg policy sends every fetch of the object (the second of a two-object task too) to "
                    "the source the goal names, not only the first")
    pl.add_argument("--mode", default="planS", choices=["planD", "planS", "planF"])
    pl.add_argument("--backtrack", action="store_true", help="replay episodes with the backtracking controller")
    pl.add_argument("--signal-noise", type=_signal_noise, default=(0.0, 0.0), metavar="S_FLIP,R_STD",
                    help="noise on the replay's simulated S/R: each S flips with probability S_FLIP, each R gets "
                    "Gaussian noise of std R_STD (default 0,0: the oracle signal)")
    pl.add_argument("--signal-seed", type=int, default=0, help="seed of the signal noise")
    pl.add_argument("--scene", action="store_true",
                    help="give the planner the scene id (scene.floor_plan) for scene-conditioned priors")
    pl.add_argument("--limit", type=int, help="at most this many annotations")
    pl.add_argument("--k", type=int, default=5, help="similar subtasks retrieved per step")
    pl.add_argument("--kg-url", help="knowledge service URL (default EVENTKG_KG_API_URL)")
    pl.add_argument("--concurrency", type=int, default=16, help="episodes planned at once")
    pl.add_argument("--quiet", action="store_true", help="no progress bars")
    pl.add_argument("--json", action="store_true", help="print the result as JSON")
    pl.add_argument("--plans", type=Path, metavar="FILE",
                    help="write each episode's goal-only plan, the gold one and both readings of the goal here "
                    "(JSON lines; scripts/plan_errors.py FILE prints where the plans go wrong)")
    pl.set_defaults(handler=_plan)


def _add_grounding(evals: argparse._SubParsersAction) -> None:
    """`eval grounding`."""
    gr = evals.add_parser("grounding", help="the kg policy's reading of ALFRED goals vs their pddl_params")
    gr.add_argument("--alfred", type=Path, default=DEFAULT_DATA_DIR,
                    help="data root (or ALFRED folder) holding json_2.1.0/<split>")
    gr.add_argument("--split", required=True, help="split to evaluate, e.g. valid_seen or train-holdout")
    gr.add_argument("--train-split", default="train", help="split the word priors are learnt from")
    gr.add_argument("--scene", action="store_true", help="condition the word priors on the scene id")
    gr.add_argument("--limit", type=int, help="at most this many annotations")
    gr.add_argument("--json", action="store_true", help="print the result as JSON")
    gr.set_defaults(handler=_grounding)


def _add_nav(evals: argparse._SubParsersAction) -> None:
    """`eval nav`."""
    nv = evals.add_parser("nav", help="R2R/REVERIE navigation on the Matterport3D graphs (agent + baselines)")
    nv.add_argument("--data", type=Path, default=DEFAULT_DATA_DIR,
                   help="data root holding r2r/, reverie/ (with BBox/) and mp3d/connectivity/")
    nv.add_argument("--dataset", required=True, choices=["r2r", "reverie"])
    nv.add_argument("--split", required=True, help="split to evaluate, e.g. val_seen")
    nv.add_argument("--mode", default="base", choices=["base", "planD", "planS", "planF"],
                   help="base: no planner (the whole instruction is the one subtask); plan*: the planner service")
    nv.add_argument("--policy", default="kg", choices=["kg", "llm"], help="the planner's policy (plan modes)")
    nv.add_argument("--model", help="the action model: heuristic, or a checkpoint written by "
                    "eventkg train action-model, or several comma-separated (an ensemble: outputs averaged; "
                    "default EVENTKG_ACTION_MODEL, heuristic)")
    # Each needs --backtrack (NavEvalOptions refuses them without it: they would change nothing).
    bt = nv.add_argument_group("backtracking (each needs --backtrack)")
    bt.add_argument("--threshold", type=float,
                    help="backtracking threshold x (default EVENTKG_BACKTRACK_THRESHOLD, 0.25)")
    bt.add_argument("--threshold-by-move", type=_thresholds, metavar="X1,X2,...",
                    help="backtracking thresholds per move of a subtask instead of one x: X1 on its first move, "
                    "X2 on its second, ..., the last one on every later move (R's level rises with the move "
                    "index; default: one x, --threshold)")
    nv.add_argument("--backtrack", action="store_true", help="enable the backtracking controller's priority 2")
    nv.add_argument("--free-walk-back", action=argparse.BooleanOptionalAction, default=True,
                    help="a walk back after a backtrack counts in TL but not in the --max-moves budget, which then "
                    "limits the agent's own moves (default); --no-free-walk-back: it spends the budget too")
    bt.add_argument("--backtrack-rule", choices=["paper", "cautious"],
                    help="with --backtrack: the paper's rule (R judged on every move, retry from the subtask's start, "
                    "no limit) or cautious (R judged on a subtask's first 2 moves, at most 1 backtrack per "
                    "episode, start-unvisited retry); --retry, --backtrack-max-step and --max-backtracks override "
                    "its parts (default: cautious for a learned model on REVERIE, where the paper's rule "
                    "loses 6.5 SR points on val_seen, else paper)")
    bt.add_argument("--retry", choices=["start", "best-r", "start-unvisited", "least-sure"],
                    help="where a backtrack returns to (default: the backtrack rule's): start (the subtask's "
                    "start, avoiding the failed first "
                    "moves), best-r (the viewpoint of the subtask's path where R was highest, resuming from there "
                    "and avoiding the move the abandoned attempt made there), start-unvisited (start, and the "
                    "retry never steps onto a viewpoint already visited) or least-sure (as best-r, at the "
                    "decision whose top-1 minus top-2 action probability was smallest; a model without margins: "
                    "start)")
    bt.add_argument("--least-sure-below", type=float, metavar="M",
                    help="with --retry least-sure: return to the least sure decision only when its margin is "
                    "below M, else to the subtask's start (default: always there)")
    nv.add_argument("--rewind", choices=["off", "best-stop"], default="off",
                    help="when the episode's last subtask ends without the model judging it done (its steps or "
                    "the move budget spent): best-stop walks back along that subtask's path to the viewpoint "
                    "where the model's STOP probability was highest (on REVERIE only where the objects around "
                    "name the target) and ends there; the walk counts "
                    "in TL (needs --free-walk-back; default off; not the paper's rule)")
    bt.add_argument("--r-reading", choices=["head", "policy", "back"], default="head",
                    help="learned models: what the backtracking rule reads as R: the R head (the paper's), "
                    "policy (the policy's probability of the move it made) or back (one less the policy's "
                    "probability of going back where it came from, judging the move before); the R head "
                    "barely tells the agent's own wrong turns from right ones (docs/navigation.md, Session 17)")
    bt.add_argument("--oracle-r", action="store_true",
                    help="ORACLE ablation, with --backtrack: the model's moves and S, but R read from the goal "
                    "(0.9 after a move that brings the agent closer to the gold path's end, else 0.1), so the "
                    "rule fires on every wrong turn: what backtracking could gain with a perfect R")
    bt.add_argument("--oracle-flip", type=float, default=0.0, metavar="F",
                    help="with --oracle-r: turn each reading over with probability F (seeded by --seed), an R "
                    "of AUC 1 - F: what a learned R must reach for a gain (default 0)")
    bt.add_argument("--restore-heading", action="store_true",
                    help="after a walk back, turn in place to face the way the agent faced when it first stood there")
    nv.add_argument("--done-needs-target", action=argparse.BooleanOptionalAction, default=None,
                    help="learned models: STOP only where the objects around name the instruction's target word, "
                    "S = 1 only on a move toward it, else search on (REVERIE: success is seeing the target; "
                    "default: on for REVERIE with a learned model, off otherwise)")
    from services.agent.nav_model.model import COMBINES

    bt.add_argument("--ensemble-r", default="mean", choices=COMBINES,
                    help="an ensemble's R for the backtracking rule: the members' mean (default), min, median, "
                    "max, mean-std (the mean less their standard deviation: low where they disagree), or mean-agree "
                    "(the mean times the share of members whose own choice is the chosen move)")
    nv.add_argument("--ensemble-s", default="mean", choices=COMBINES,
                    help="an ensemble's S (subtask done at >= 0.5): combined across members as --ensemble-r "
                    "(median: a majority vote)")
    bt.add_argument("--backtrack-max-step", type=int, metavar="N",
                    help="with --backtrack: judge R (below x, or falling W times) only on the first N moves of a "
                    "subtask; later moves never backtrack (default: the backtrack rule's)")
    bt.add_argument("--max-backtracks", type=int, metavar="K",
                    help="with --backtrack: at most K backtracks per episode, then R is no longer judged "
                    "(default: the backtrack rule's)")
    bt.add_argument("--audit", action="store_true",
                    help="with --backtrack: also run every episode without backtracking and report, paired, the "
                    "episodes backtracking recovered and broke (JSON backtrack_audit.paired)")
    bt.add_argument("--audit-moves", type=Path, metavar="FILE",
                    help="with --backtrack --audit: write the paired run without backtracking's moves here (JSON: "
                    "instr_id, move index, viewpoint, R, closer, on course, success per move)")
    nv.add_argument("--limit", type=int, help="at most this many instructions")
    nv.add_argument("--kg-url", help="kg_api URL: take D_avg (for W) from its /v1/stats instead of the train split")
    nv.add_argument("--planner-url", help="planner service URL (default EVENTKG_PLANNER_URL, http://127.0.0.1:8300)")
    nv.add_argument("--max-moves", type=int, help="moves per episode (default EVENTKG_MAX_MOVES, 15)")
    nv.add_argument("--k", type=int, default=5, help="similar subtasks the planner retrieves per step")
    nv.add_argument("--seed", type=int, default=0, help="seed of the random baseline")
    nv.add_argument("--train-split", default="train", help="split D_avg and the heuristic's prior are measured on")
    nv.add_argument("--no-baselines", action="store_true", help="skip the shortest/random/stop rows")
    nv.add_argument("--trajectories", type=Path,
                   help="write the agent's trajectories here, in the R2R/REVERIE result format "
                   "([{instr_id, trajectory: [[viewpoint, heading, elevation], ...]}]) for the official scripts")
    nv.add_argument("--episodes", type=Path, metavar="FILE",
                    help="write every episode whole here (JSON list: gold and agent paths, the pieces with their "
                    "first and last move, S and R per move, the backtracks; docs/nav-episodes.schema.json), "
                    "for `eventkg serve web`")
    nv.add_argument("--quiet", action="store_true", help="no progress bar (it goes to stderr)")
    nv.add_argument("--json", action="store_true", help="print the result as JSON")
    nv.set_defaults(handler=_nav)


def _add_calibration(evals: argparse._SubParsersAction) -> None:
    """`eval calibration`."""
    ca = evals.add_parser("calibration", help="S and R calibration of a learned action model on gold paths")
    ca.add_argument("--model", required=True,
                    help="checkpoint written by eventkg train action-model, or several comma-separated "
                    "(an ensemble: outputs averaged, as eval nav --model)")
    ca.add_argument("--data", type=Path, default=DEFAULT_DATA_DIR, help="data root (r2r/, reverie/, mp3d/)")
    ca.add_argument("--dataset", required=True, choices=["r2r", "reverie"])
    ca.add_argument("--split", required=True, help="split, e.g. val_seen")
    ca.add_argument("--fgr2r", type=Path, help="R2R: FGR2R file; use its human sub-paths (chunk_view) as the units")
    ca.add_argument("--limit", type=int, help="at most this many instructions")
    ca.add_argument("--seed", type=int, default=0, help="seed of the random rollouts")
    ca.add_argument("--json", action="store_true", help="print the result as JSON")
    ca.set_defaults(handler=_calibration)
