"""Evaluation metrics: ALFRED's SR, GC, PLWSR, PLWGC, the R2R/REVERIE TL, NE, SR, SPL, OSR, and the AUC
the S and R calibration reads.

Pure functions over numbers. ALFRED aggregation follows the official evaluation
(askforalfred/alfred `models/eval/eval_task.py`): SR is the mean of episode successes, GC is
micro-averaged (completed goal conditions over all goal conditions), and the path-length-weighted
metrics are averaged with each episode weighted by its expert path length L*.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

SUCCESS_DISTANCE_M = 3.0  # R2R/REVERIE: success is stopping within 3 m of the goal


def path_weight(expert_length: float, agent_length: float) -> float:
    """L* / max(L, L*): 1 for a path no longer than the expert's, less for a longer one.

    Both zero (nothing to do, nothing done) weighs 1.
    """
    if expert_length < 0 or agent_length < 0:
        raise ValueError(f"path lengths must be >= 0, got L*={expert_length}, L={agent_length}")
    longest = max(agent_length, expert_length)
    return 1.0 if longest == 0 else expert_length / longest


def path_weighted(score: float, expert_length: float, agent_length: float) -> float:
    """A metric in [0, 1] weighted by path length: score x L* / max(L, L*) (ALFRED's PLW*)."""
    return score * path_weight(expert_length, agent_length)


def alfred_episode(completed: int, total: int, expert_length: int, agent_length: int) -> dict[str, float]:
    """One ALFRED episode's metrics from its goal conditions and path lengths.

    SR = 1 if every goal condition is met, GC = completed / total, PLWSR = SR x L*/max(L, L*),
    PLWGC = GC x L*/max(L, L*).
    """
    if total < 1 or not 0 <= completed <= total:
        raise ValueError(f"need 0 <= completed <= total and total >= 1, got {completed}/{total}")
    sr = 1.0 if completed == total else 0.0
    gc = completed / total
    return {"SR": sr, "GC": gc, "PLWSR": path_weighted(sr, expert_length, agent_length),
            "PLWGC": path_weighted(gc, expert_length, agent_length)}


def alfred_summary(episodes: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Aggregate episode metric dicts (keys `completed`, `total`, `expert_path_length`,
    `path_length`, as `AlfredReplayEnvironment.measure()` gives) the official ALFRED way:

    SR = mean success; GC = sum(completed) / sum(total); PLWSR = sum(SR_e x w_e x L*_e) / sum(L*_e)
    and PLWGC = sum(GC_e x w_e x L*_e) / sum(L*_e), with w_e = L*_e / max(L_e, L*_e).
    The result names the environment(s) the episodes came from.
    """
    rows = list(episodes)
    if not rows:
        raise ValueError("no episodes to aggregate")
    per = [alfred_episode(e["completed"], e["total"], e["expert_path_length"], e["path_length"])
           for e in rows]
    expert = [float(e["expert_path_length"]) for e in rows]
    total_expert = sum(expert)

    def weighted(key: str) -> float:
        if total_expert == 0:
            return sum(p[key] for p in per) / len(per)
        return sum(p[key] * w for p, w in zip(per, expert, strict=True)) / total_expert

    return {
        "environment": sorted({str(e.get("environment", "unknown")) for e in rows}),
        "episodes": len(rows),
        "SR": sum(p["SR"] for p in per) / len(per),
        "GC": sum(e["completed"] for e in rows) / sum(e["total"] for e in rows),
        "PLWSR": weighted("PLWSR"),
        "PLWGC": weighted("PLWGC"),
    }


# --- R2R / REVERIE (services/agent/environments/mp3d_graph.py) ---
# R2R: Matterport3DSimulator tasks/R2R/eval.py. NE is the shortest-path distance from the final
# viewpoint to the goal (path[-1]); SR counts NE < 3 m (strict: `i < self.error_margin`); OSR counts
# the trajectory viewpoint nearest to the goal being < 3 m; TL sums the walked edges. SPL (Anderson
# et al. 2018, "On Evaluation of Embodied Navigation Agents") is S x l / max(p, l), l the
# shortest-path length from start to goal, p = TL.
# REVERIE: YuankaiQi/REVERIE tasks/REVERIE/eval_release.py. SR: the target objId is among the
# objects with a non-empty visible_pos in the final viewpoint's BBox file; OSR: the same at any
# trajectory viewpoint; SPL = SR x l / max(TL, l), l the shortest path from path[0] to path[-1].

def trajectory_length(edge_lengths: Iterable[float]) -> float:
    """TL: the length in metres of the path the agent walked (sum of its traversed edges)."""
    return float(sum(edge_lengths))


def navigation_error(final_distance: float) -> float:
    """NE: geodesic distance in metres from the agent's final position to the goal (identity; for
    symmetry with the other helpers, and to reject negative distances)."""
    if final_distance < 0:
        raise ValueError(f"distance must be >= 0, got {final_distance}")
    return float(final_distance)


def nav_success(final_distance: float, threshold: float = SUCCESS_DISTANCE_M) -> float:
    """SR of one R2R episode: 1 when the agent stops strictly closer than `threshold` (3 m) to the goal."""
    return 1.0 if navigation_error(final_distance) < threshold else 0.0


def spl(success: float, shortest_length: float, path_length: float) -> float:
    """SPL of one episode (Anderson et al. 2018): S x l / max(p, l), l the shortest-path length from
    start to goal and p the length walked."""
    return path_weighted(success, shortest_length, path_length)


def oracle_success(distances_along_path: Sequence[float], threshold: float = SUCCESS_DISTANCE_M) -> float:
    """OSR of one R2R episode: 1 when the trajectory viewpoint nearest to the goal is strictly within
    `threshold`. REVERIE's variant (a trajectory viewpoint from which the target object is visible)
    is a boolean the caller computes from the BBox files (`reverie_episode`)."""
    if not distances_along_path:
        raise ValueError("need at least one position along the path")
    return 1.0 if min(distances_along_path) < threshold else 0.0


def vln_episode(path_length: float, shortest_length: float, final_distance: float,
                distances_along_path: Sequence[float] | None = None, oracle: bool | None = None,
                threshold: float = SUCCESS_DISTANCE_M, success: bool | None = None) -> dict[str, float]:
    """TL, NE, SR, SPL and OSR of one R2R/REVERIE episode. SR comes from `success` when given (REVERIE),
    else from the final distance; OSR from `oracle` when given, else from `distances_along_path`,
    else from the final distance alone."""
    sr = (1.0 if success else 0.0) if success is not None else nav_success(final_distance, threshold)
    if oracle is not None:
        osr = 1.0 if oracle else 0.0
    else:
        osr = oracle_success(distances_along_path or [final_distance], threshold)
    return {"TL": float(path_length), "NE": navigation_error(final_distance), "SR": sr,
            "SPL": spl(sr, shortest_length, path_length), "OSR": osr}


def r2r_episode(path_length: float, shortest_length: float,
                distances_along_path: Sequence[float]) -> dict[str, float]:
    """One R2R episode from the goal distance of every trajectory viewpoint (start first, final last)."""
    if not distances_along_path:
        raise ValueError("need at least the start position")
    return vln_episode(path_length, shortest_length, distances_along_path[-1], distances_along_path)


def reverie_episode(path_length: float, shortest_length: float, final_distance: float,
                    target_visible_at_end: bool, target_visible_on_path: bool) -> dict[str, float]:
    """One REVERIE episode: SR/OSR from the target object's visibility (BBox files), NE as R2R's."""
    return vln_episode(path_length, shortest_length, final_distance, oracle=target_visible_on_path,
                       success=target_visible_at_end)


VLN_KEYS = ("TL", "NE", "SR", "SPL", "OSR")


def vln_summary(episodes: Iterable[Mapping[str, float]]) -> dict[str, float]:
    """Means of TL, NE, SR, SPL, OSR over episodes (both benchmarks report plain means)."""
    rows = list(episodes)
    if not rows:
        raise ValueError("no episodes to aggregate")
    return {"episodes": len(rows), **{k: sum(float(r[k]) for r in rows) / len(rows) for k in VLN_KEYS}}


def auc(scores: Sequence[float], positive: Sequence[bool]) -> float | None:
    """Area under the ROC curve (ties count half); None without both classes."""
    pos = [s for s, p in zip(scores, positive, strict=True) if p]
    neg = [s for s, p in zip(scores, positive, strict=True) if not p]
    if not pos or not neg:
        return None
    allv = np.array(pos + neg)
    order = allv.argsort(kind="mergesort")
    ranks = np.empty(len(allv))
    sorted_v = allv[order]
    i = 0
    while i < len(allv):
        j = i
        while j + 1 < len(allv) and sorted_v[j + 1] == sorted_v[i]:
            j += 1
        ranks[order[i:j + 1]] = (i + j) / 2 + 1
        i = j + 1
    r_pos = ranks[:len(pos)].sum()
    return float((r_pos - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg)))


def cluster_bootstrap(values: Sequence[float], clusters: Sequence[str], n: int = 2000, seed: int = 0,
                      level: float = 0.95) -> tuple[float, float] | None:
    """A percentile bootstrap interval of the mean of `values` resampling whole clusters (scans:
    episodes of one house are not independent); None with fewer than two clusters."""
    groups: dict[str, list[float]] = {}
    for v, c in zip(values, clusters, strict=True):
        groups.setdefault(c, []).append(float(v))
    if len(groups) < 2:
        return None
    sums = np.array([sum(g) for g in groups.values()])
    counts = np.array([len(g) for g in groups.values()])
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(groups), size=(n, len(groups)))
    means = sums[picks].sum(axis=1) / counts[picks].sum(axis=1)
    tail = (1.0 - level) / 2
    return float(np.quantile(means, tail)), float(np.quantile(means, 1.0 - tail))
