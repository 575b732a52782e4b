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
    from evaluation.run_config import build
    from services.planner.settings import get_settings

    settings = get_settings()
    given = {k: v for k, v in {"train_split": args.train_split, "train_limit": args.train_limit,
                               "policy": args.policy, "mode": args.mode, "backtrack": args.backtrack,
                               "use_scene": args.scene, "limit": args.limit, "plans": args.plans}.items()
             if v is not None}
    if args.quiet:
        given["progress"] = False
    opts = build(EvalOptions, "plan", {"alfred_dir": args.alfred, "split": args.split,
                                       "kg_url": args.kg_url or settings.kg_api_url},
                 preset=args.preset, config=args.config, given=given, sets=args.set)
    result = asyncio.run(run_evaluation(opts, settings))
    print(json.dumps(result, indent=2) if args.json else _plan_table(result))
    return 0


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
    from evaluation.run_config import build

    given = {k: v for k, v in {"mode": args.mode, "policy": args.policy, "model": args.model,
                               "backtrack": args.backtrack, "limit": args.limit, "kg_url": args.kg_url,
                               "planner_url": args.planner_url, "train_split": args.train_split,
                               "instruction": args.instruction, "observation": args.observation}.items()
             if v is not None}
    if args.quiet:
        given["progress"] = False
    opts = build(NavEvalOptions, "nav", {"data_dir": args.data, "dataset": args.dataset, "split": args.split},
                 preset=args.preset, config=args.config, given=given, sets=args.set)
    result = run_nav_evaluation(opts, trajectories=args.trajectories, episodes_file=args.episodes)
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


def _ends(args: argparse.Namespace) -> int:
    from evaluation.end_probe import format_probe, run_end_probe

    result = run_end_probe(args.data, args.dataset, args.split, args.kg_url, args.limit)
    print(json.dumps(result, indent=2) if args.json else format_probe(result))
    return 0


def _plan_diff(args: argparse.Namespace) -> int:
    from evaluation.plan_diff import compare_plans, format_diff

    result = compare_plans(args.a, args.b)
    print(json.dumps(result, indent=2) if args.json else format_diff(result))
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
    _add_ends(evals)
    _add_plan_diff(evals)


def _add_plan_diff(evals: argparse._SubParsersAction) -> None:
    """`eval plan-diff`."""
    pd = evals.add_parser("plan-diff", help="on how many episodes two navigation runs planned differently "
                          "(e.g. planS vs planF), and their SR there")
    pd.add_argument("a", type=Path, help="the first run's `eval nav --episodes` file")
    pd.add_argument("b", type=Path, help="the second run's, of the same episodes")
    pd.add_argument("--json", action="store_true", help="print the result as JSON")
    pd.set_defaults(handler=_plan_diff)


def _add_ends(evals: argparse._SubParsersAction) -> None:
    """`eval ends`."""
    en = evals.add_parser("ends", help="whether the graph's ENDS_NEAR recognises where R2R/REVERIE steps end "
                          "(AUC over each path's viewpoints, against the step's own words)")
    en.add_argument("--data", type=Path, default=DEFAULT_DATA_DIR, help="data root (r2r/, reverie/ with BBox/)")
    en.add_argument("--dataset", required=True, choices=["r2r", "reverie"])
    en.add_argument("--split", required=True, help="split whose steps are scored, e.g. dev-unseen")
    en.add_argument("--kg-url", required=True, help="kg_api over a graph that holds none of the split")
    en.add_argument("--limit", type=int, help="at most this many tasks")
    en.add_argument("--json", action="store_true", help="print the result as JSON")
    en.set_defaults(handler=_ends)


def _add_extraction(evals: argparse._SubParsersAction) -> None:
    """`eval extraction`."""
    ex = evals.add_parser("extraction", help="boundary precision/recall/F1 of subtask extraction vs FGR2R")
    ex.add_argument("--fgr2r", required=True, type=Path,
                    help="FGR2R file with human splits, e.g. ../shared/data/fgr2r/FGR2R_val_seen.json")
    ex.add_argument("--extractor", choices=["rule", "punct"], default="rule", help="splitter to score")
    ex.add_argument("--json", action="store_true", help="print the scores as JSON")
    ex.set_defaults(handler=_extraction)


def _add_plan(evals: argparse._SubParsersAction) -> None:
    """`eval plan`: the run's main options here; the kg policy's knobs and the ablations in a preset,
    a config file or --set."""
    from evaluation.plan_baselines import NEAREST_GOAL, ORACLE_MODE_PLAN
    from evaluation.run_config import preset_names
    from kg_schema.modes import PlanMode, PolicyName, values

    pl = evals.add_parser("plan", help="ALFRED plan accuracy from the goal alone (HLP) and replay episodes",
                          epilog="The kg policy's configuration (goal_k, chain_k, graph_weight, chain_weight, "
                          "scene_k, ...) and the ablations (oracle_grounding, named_source, signal_noise, "
                          "signal_seed, k, concurrency) are keys of --config / --preset / --set: "
                          "docs/evaluation.md, \"Configuration\".")
    pl.add_argument("--alfred", type=Path, default=DEFAULT_DATA_DIR,
                    help="data root (or ALFRED folder) holding json_2.1.0/<split>")
    pl.add_argument("--split", required=True,
                    help="split to evaluate: valid_seen, or one carved from train: dev-unseen (held-out floor "
                    "plans), train-holdout (a fixed 1/20 of train's trajectories in seen floor plans)")
    pl.add_argument("--train-split", help="split the kg policy's plan model learns from (default train; must not "
                    "overlap --split: train-fit for the splits carved from train)")
    pl.add_argument("--train-limit", type=int, help="at most this many train annotations for the plan model")
    pl.add_argument("--policy", choices=[*values(PolicyName), NEAREST_GOAL, ORACLE_MODE_PLAN],
                    help=f"planner policy (default kg); baselines: {NEAREST_GOAL} (copy the most similar train "
                    f"goal's plan), {ORACLE_MODE_PLAN} (ORACLE: the gold pddl_params, then their most common "
                    "train plan)")
    pl.add_argument("--mode", choices=values(PlanMode), help="how the planner uses the graph (default planS)")
    pl.add_argument("--backtrack", action="store_true", default=None,
                    help="replay episodes with the backtracking controller")
    pl.add_argument("--scene", action="store_true", default=None,
                    help="give the planner the scene id (scene.floor_plan) for scene-conditioned priors")
    pl.add_argument("--limit", type=int, help="at most this many annotations")
    pl.add_argument("--kg-url", help="knowledge service URL (default EVENTKG_KG_API_URL)")
    pl.add_argument("--config", type=Path, metavar="FILE", help="a TOML file of run options (flat keys)")
    pl.add_argument("--preset", choices=preset_names("plan"), help="a named configuration shipped in the repo")
    pl.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="one run option, over the preset and the config file (repeatable; VALUE in TOML)")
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
    """`eval nav`: the run's main options here; every other knob in a preset, a config file or --set."""
    from evaluation.run_config import preset_names
    from kg_schema.modes import NavDataset, NavMode, PolicyName, values

    nv = evals.add_parser("nav", help="R2R/REVERIE navigation on the Matterport3D graphs (agent + baselines)",
                          epilog="Every other option (threshold, retry, rewind, max_moves, k, baselines, seed, "
                          "the ORACLE and audit ablations, ...) is a key of --config / --preset / --set: "
                          "docs/navigation.md, \"Configuration\".")
    nv.add_argument("--data", type=Path, default=DEFAULT_DATA_DIR,
                    help="data root holding r2r/, reverie/ (with BBox/) and mp3d/connectivity/")
    nv.add_argument("--dataset", required=True, choices=values(NavDataset))
    nv.add_argument("--split", required=True,
                    help="split to evaluate: val_seen, or one carved from train: dev-unseen (held-out houses), "
                    "train-holdout (held-out records, seen houses), train-fit")
    nv.add_argument("--mode", choices=values(NavMode),
                    help="base (default): no planner, the whole instruction is the one subtask; plan*: the planner")
    nv.add_argument("--policy", choices=values(PolicyName), help="the planner's policy in plan modes (default kg)")
    nv.add_argument("--model", help="the action model: heuristic, or a checkpoint written by eventkg train "
                    "action-model, or several comma-separated (an ensemble; default EVENTKG_ACTION_MODEL)")
    nv.add_argument("--backtrack", action="store_true", default=None,
                    help="the backtracking controller's priority 2 (the rule: the presets paper / cautious)")
    nv.add_argument("--instruction", choices=["full", "coarse"],
                    help="full (default): the dataset's instruction; coarse (R2R): only its goal, the last sentence "
                    "(the last two when it is shorter than 4 words), so the planner must supply the route")
    nv.add_argument("--observation", choices=["oracle", "detector"],
                    help="the object names the agent sees: the annotated boxes (oracle, default; REVERIE's success "
                    "test reads the same boxes) or a seeded detector's (30%% missed, 10%% swapped for another "
                    "object of the house; detector_miss / detector_swap)")
    nv.add_argument("--limit", type=int, help="at most this many instructions")
    nv.add_argument("--kg-url", help="kg_api URL: take D_avg (for W) from its /v1/stats instead of the train split")
    nv.add_argument("--planner-url", help="planner service URL (default EVENTKG_PLANNER_URL, http://127.0.0.1:8300)")
    nv.add_argument("--train-split", help="split D_avg and the heuristic's prior are measured on (default train; "
                    "train-fit for the splits carved from train)")
    nv.add_argument("--config", type=Path, metavar="FILE", help="a TOML file of run options (flat keys)")
    nv.add_argument("--preset", choices=preset_names("nav"), help="a named configuration shipped in the repo")
    nv.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="one run option, over the preset and the config file (repeatable; VALUE in TOML)")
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
