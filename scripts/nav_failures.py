"""Where REVERIE (or R2R) episodes fail, from the agent's trajectories (`eventkg eval nav ... --trajectories F`).

    eventkg eval nav --data DIR --dataset reverie --split train --limit 600 --model M --set baselines=false \
        --trajectories traj.json
    python scripts/nav_failures.py --data DIR --dataset reverie --split train --trajectories traj.json [--json]
    python scripts/nav_failures.py --data DIR --dataset r2r --split train --trajectories a.json --against b.json

Per episode (the evaluation knows the goal; the agent never did): success, whether the walk ever
stood where the goal counts as reached (REVERIE: the target object visible; R2R: within 3 m of the
goal), the moves made, whether it stopped where it started, whether the instruction's target word
(the agent's own rule, `target_words.read_target`) named an object at the stop, how close (shortest
path, metres) it came to the nearest success viewpoint and where it ended, the share of its moves
that brought it closer, and revisits. Prints the shares over all episodes and over the failures.

`--against B`: the episodes of both runs paired by instr_id instead: won (a success here, not in B),
lost (the reverse), and how many succeed or fail in both; net = won - lost.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.agent.environments.mp3d_graph import Mp3dWorld, NavEpisode
from services.agent.heuristic_model import landmark_match
from services.agent.nav_model.target_words import read_target
from services.agent.nav_split import read_episodes

SUCCESS_METRES = 3.0


def success_viewpoints(world: Mp3dWorld, ep: NavEpisode) -> set[str]:
    graph = world.graph(ep.scan)
    if ep.dataset == "reverie" and ep.obj_id is not None:
        return {vp for vp in graph.positions if world.target_visible(ep.scan, vp, ep.obj_id)}
    to_goal = graph.distances_to(ep.path[-1])
    return {vp for vp, d in to_goal.items() if d < SUCCESS_METRES}


def episode_facts(world: Mp3dWorld, ep: NavEpisode, walk: Sequence[str]) -> dict[str, Any]:
    graph = world.graph(ep.scan)
    goals = success_viewpoints(world, ep)
    near = {vp: min((graph.distance(vp, g) for g in goals), default=math.inf) for vp in set(walk) | {ep.path[0]}}
    closer = [near[b] < near[a] for a, b in itertools.pairwise(walk)]
    target = read_target(ep.instruction)
    names_at_stop = [o.name for o in world.objects(ep.scan, walk[-1])]
    return {
        "success": walk[-1] in goals,
        "reached_ever": any(vp in goals for vp in walk),
        "moves": len(walk) - 1,
        "stayed_at_start": len(walk) == 1,
        "target_word_at_stop": bool(target.head) and landmark_match((target.head,), names_at_stop) > 0,
        "start_m": near[ep.path[0]], "closest_m": min(near[vp] for vp in walk), "final_m": near[walk[-1]],
        "closer_share": sum(closer) / len(closer) if closer else None,
        "revisits": len(walk) - len(set(walk)),
    }


def summarise(facts: list[dict[str, Any]], budget: int) -> dict[str, Any]:
    def share(rows: list[dict[str, Any]], key: str) -> float | None:
        return round(sum(bool(r[key]) for r in rows) / len(rows), 4) if rows else None

    def mean(rows: list[dict[str, Any]], key: str) -> float | None:
        vals = [r[key] for r in rows if r[key] is not None and math.isfinite(r[key])]
        return round(sum(vals) / len(vals), 3) if vals else None

    fails = [f for f in facts if not f["success"]]
    out: dict[str, Any] = {"episodes": len(facts), "failure_count": len(fails)}
    for name, rows in (("all", facts), ("failures", fails)):
        out[name] = {
            "success": share(rows, "success"), "reached_ever": share(rows, "reached_ever"),
            "stayed_at_start": share(rows, "stayed_at_start"),
            "ended_on_budget": round(sum(r["moves"] >= budget for r in rows) / len(rows), 4) if rows else None,
            "target_word_at_stop": share(rows, "target_word_at_stop"),
            "mean_moves": mean(rows, "moves"), "mean_start_m": mean(rows, "start_m"),
            "mean_closest_m": mean(rows, "closest_m"), "mean_final_m": mean(rows, "final_m"),
            "mean_closer_share": mean(rows, "closer_share"), "mean_revisits": mean(rows, "revisits"),
            "moves_histogram": {str(m): sum(r["moves"] == m for r in rows) for m in range(budget + 1)},
        }
    return out


def compare(world: Mp3dWorld, episodes: Sequence[NavEpisode], walks: dict[str, list[str]],
            against: dict[str, list[str]]) -> dict[str, Any]:
    """Pair the episodes both runs walked: won / lost / both / neither (successes of `walks` vs `against`)."""
    counts = {"episodes": 0, "won": 0, "lost": 0, "both": 0, "neither": 0}
    won_ids: list[str] = []
    lost_ids: list[str] = []
    for ep in episodes:
        if ep.instr_id not in walks or ep.instr_id not in against:
            continue
        goals = success_viewpoints(world, ep)
        here, there = walks[ep.instr_id][-1] in goals, against[ep.instr_id][-1] in goals
        counts["episodes"] += 1
        key = "both" if here and there else "won" if here else "lost" if there else "neither"
        counts[key] += 1
        (won_ids if key == "won" else lost_ids if key == "lost" else []).append(ep.instr_id)
    return {**counts, "net": counts["won"] - counts["lost"], "won_ids": won_ids, "lost_ids": lost_ids}


def _read_walks(path: Path) -> dict[str, list[str]]:
    rows = json.loads(path.read_text())
    return {row["instr_id"]: [p[0] for p in row["trajectory"]] for row in rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--dataset", required=True, choices=["r2r", "reverie"])
    ap.add_argument("--split", required=True)
    ap.add_argument("--trajectories", type=Path, required=True, help="the file eval nav --trajectories wrote")
    ap.add_argument("--against", type=Path, help="another run's trajectories: print the episodes won and lost")
    ap.add_argument("--budget", type=int, default=15, help="the run's max_moves")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    walks: dict[str, dict[str, list[str]]] = {}
    for path in (args.trajectories, args.against):
        if path is None:
            continue
        try:
            walks[str(path)] = _read_walks(path)
        except (OSError, json.JSONDecodeError, KeyError, TypeError, IndexError) as exc:
            print(f"nav_failures: {path} is not an eval nav --trajectories file: {exc}", file=sys.stderr)
            return 2
    episodes, _ = read_episodes(args.data, args.dataset, args.split)
    world = Mp3dWorld(args.data)
    if args.against is not None:
        paired = compare(world, episodes, walks[str(args.trajectories)], walks[str(args.against)])
        if args.json:
            print(json.dumps(paired, indent=2))
        else:
            print(" ".join(f"{k} {paired[k]}" for k in ("episodes", "won", "lost", "net", "both", "neither")))
        return 0
    walks_here = walks[str(args.trajectories)]
    facts = [episode_facts(world, ep, walks_here[ep.instr_id]) for ep in episodes if ep.instr_id in walks_here]
    result = summarise(facts, args.budget)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{result['episodes']} episodes, {result['failure_count']} failures (columns: all, failures)")
    for key, value in result["all"].items():
        if key != "moves_histogram":
            print(f"  {key:<22}{value!s:>10}{result['failures'][key]!s:>10}")
    print(f"  moves (all): {result['all']['moves_histogram']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
