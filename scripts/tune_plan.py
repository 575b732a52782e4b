"""Sweep the kg policy's settings on goal-only plans (HLP, interaction) in one process.

    python scripts/tune_plan.py --kg-url http://127.0.0.1:8120 --split train-holdout --train-split train-fit \
        "goal_k=0" "scene_k=5" "scene_k=5,scene_vote=3" ...

Each positional argument is one configuration: comma-separated KgPolicy settings (graph_weight,
chain_weight, goal_k, scene_k, scene_vote, scene_share, source_every_fetch=0|1) over the defaults, and
the planner core's
`chain_k` (the similar train tasks retrieved with their chains: the pool goal_k and the chain vote
read; a new chain_k costs one retrieval per goal). All configurations share one plan model and one
retrieval cache, so a row costs the rollouts only; the replay and next-subtask metrics are not
measured (use `eventkg eval plan` for a table row). The leak guard of `eventkg eval plan` applies.
Prints a Markdown table; `--out` appends each row's JSON line; `--plans DIR` writes each
configuration's per-episode plans (`DIR/<config>.jsonl`, the file `scripts/plan_errors.py` reads).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from evaluation.plan import (
    EVAL_CACHE_SIZE,
    EvalOptions,
    Evaluator,
    _run_all,
    _scene_of,
    check_provenance,
    check_splits,
    hlp_scores,
    load_episodes,
    write_plans,
)
from kg_schema.graph import Dataset
from services.kg_api.client import AsyncKgApiClient
from services.planner.alfred.source import load_plan_model
from services.planner.core import PlannerCore
from services.planner.knowledge import Knowledge
from services.planner.policies.base import PlanContext
from services.planner.policies.kg import KgPolicy
from services.planner.policies.kg_config import KgPolicyConfig
from services.planner.schemas import PlanMode
from services.planner.settings import PolicyName
from services.planner.wiring import build_core, build_policies

FLOATS = {"graph_weight", "chain_weight", "scene_vote", "scene_share"}
INTS = {"goal_k", "scene_k"}
BOOLS = {"source_every_fetch"}
CORE_INTS = {"chain_k"}  # the planner core's, not the policy's
MAX_CHAIN_K = 50  # kg_api's limit on the similar tasks of one /v1/retrieve/start


def parse_config(text: str) -> dict[str, float | int | bool]:
    out: dict[str, float | int | bool] = {}
    for part in filter(None, text.split(",")):
        key, _, value = part.partition("=")
        if key in FLOATS:
            out[key] = float(value)
        elif key in BOOLS:
            if value.lower() not in ("0", "1", "true", "false"):
                raise SystemExit(f"{key} takes 0 or 1, got {value!r}")
            out[key] = value.lower() in ("1", "true")
        elif key in INTS | CORE_INTS:
            out[key] = int(value)
            if key == "chain_k" and not 0 <= out[key] <= MAX_CHAIN_K:
                raise SystemExit(f"chain_k must be 0-{MAX_CHAIN_K} (0: no similar tasks), got {value!r}")
        else:
            known = ", ".join(sorted(FLOATS | INTS | BOOLS | CORE_INTS))
            raise SystemExit(f"unknown setting {key!r} in {text!r}; known: {known}")
    return out


async def scene_hits(core: PlannerCore, policy: KgPolicy, episodes: list, opts: EvalOptions) -> tuple[float, float]:
    """How often the episode's own scene is the policy's first scene guess, and among its guesses."""
    assert policy.plan_model is not None
    cache: dict[str, str | None] = {}
    first = among = 0
    for ep in episodes:
        similar = await core.knowledge.similar(ep.record.text, core.chain_k, opts.mode, Dataset.ALFRED)
        ctx = PlanContext(task=ep.record.text, caption=None, history=(), dataset=Dataset.ALFRED, mode=opts.mode,
                          similar=similar)
        guesses = [s for s, _ in policy.scenes(ctx, policy.plan_model, policy.frame(ctx, policy.plan_model))]
        truth = _scene_of(ep.record, opts.alfred_dir, cache)
        first += bool(guesses) and guesses[0] == truth
        among += truth in guesses
    return first / len(episodes), among / len(episodes)


async def sweep(args: argparse.Namespace) -> int:
    opts = EvalOptions(alfred_dir=args.alfred, split=args.split, train_split=args.train_split, kg_url=args.kg_url,
                       limit=args.limit, use_scene=args.scene, mode=PlanMode(args.mode), progress=False)
    check_splits(opts)
    client = AsyncKgApiClient(opts.kg_url, timeout=60.0)
    try:
        await client.ready()
        episodes = load_episodes(opts)
        await check_provenance(client, opts, episodes)
        model = (await load_plan_model(client, opts.train_split)).model
        knowledge = Knowledge(client, cache_size=EVAL_CACHE_SIZE)  # one retrieval cache for every row
        print(f"{args.split} ({len(episodes)} episodes), plan model from {args.train_split}, mode {args.mode}"
              f"{', scene given' if args.scene else ''}\n\n| config | HLP | interaction | scene first guess | "
              "scene among guesses | seconds |\n|---|---|---|---|---|---|",
              flush=True)
        for text in args.configs:
            config = parse_config(text)
            policy_config = KgPolicyConfig(**config)
            core = build_core(knowledge, build_policies(model, policy_config, 30, None), policy_config)
            policy = core.policies[PolicyName.KG]
            assert isinstance(policy, KgPolicy)
            ev = Evaluator(core, policy, opts)
            started = time.perf_counter()
            await _run_all(episodes, ev.rollout, opts.concurrency, text, False)
            scores = hlp_scores([(ep.predicted, ep.gold_raw) for ep in episodes])
            seconds = round(time.perf_counter() - started, 1)
            first, among = await scene_hits(core, policy, episodes, opts) if not args.scene else (0.0, 0.0)
            print(f"| `{text or 'defaults'}` | {100 * scores['hlp_accuracy']:.2f} | "
                  f"{100 * scores['interaction_accuracy']:.2f} | {100 * first:.2f} | {100 * among:.2f} | {seconds} |",
                  flush=True)
            if args.plans:
                args.plans.mkdir(parents=True, exist_ok=True)
                write_plans(args.plans / f"{text or 'defaults'}.jsonl", episodes, opts.alfred_dir)
            if args.out:
                with args.out.open("a") as fh:
                    fh.write(json.dumps({"split": args.split, "train_split": args.train_split, "mode": args.mode,
                                         "scene": args.scene, "config": text, **config, **scores,
                                         "scene_first_guess": first, "scene_among_guesses": among,
                                         "episodes": len(episodes), "seconds": seconds}) + "\n")
    finally:
        await client.aclose()
    return 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("configs", nargs="+", help='e.g. "" (the defaults), "goal_k=0", "scene_k=5,scene_vote=2"')
    p.add_argument("--kg-url", required=True)
    p.add_argument("--alfred", type=Path, default=Path(__file__).resolve().parents[1].parent / "shared" / "data")
    p.add_argument("--split", default="train-holdout")
    p.add_argument("--train-split", default="train-fit")
    p.add_argument("--mode", default="planS", choices=["planS", "planF"])
    p.add_argument("--scene", action="store_true", help="give the planner the scene id")
    p.add_argument("--limit", type=int)
    p.add_argument("--out", type=Path, help="append each row as a JSON line")
    p.add_argument("--plans", type=Path, metavar="DIR",
                   help="write each configuration's plans to DIR/<config>.jsonl (scripts/plan_errors.py reads them)")
    return asyncio.run(sweep(p.parse_args()))


if __name__ == "__main__":
    raise SystemExit(main())
