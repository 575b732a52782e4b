"""Why backtracks help or fail (`eventkg eval nav --preset audit`, docs/navigation.md).

Per backtrack of the run with backtracking (the evaluation knows the goal; the agent never does):
- `on_course`: the abandoned attempt had brought the agent closer to the goal (shortest-path
  distance to `path[-1]` at the firing below the one at the attempt's start): a backtrack that
  threw progress away;
- the reason (R below x, R fell W times) and the moves walked back.
Paired per episode with the same model run without backtracking: recovered (a failure without it,
a success with it), broken (the reverse), and the episodes that ended on the move budget in either
run: the net gain is recovered - broken. On that run's moves (the model's own, in the agent's
loop; an ensemble's averaged R included), R's AUC separating the moves that bring the agent closer
to the goal from the others: what backtracking needs R to read.
By move (`by_step`: the backtracks fired on the attempt's n-th move, and how many of them on course;
`by_order`: the episode's first, second, third, fourth-and-later backtracks) and, on the run without
backtracking, per move index of a subtask (`own_by_step`): the moves, the share bringing the agent
closer, mean R, and the share of R readings below 0.05 / 0.10 / 0.15 / 0.25 (where a threshold x
would fire): whether R falls with the search's length rather than with its progress.
Within each move index also R's AUC for three readings of "going well": the move brought the agent
closer (`r_auc`), the agent stands closer than where the subtask started (`r_auc_on_course`, the
on-course test of a backtrack fired there), and the episode (without backtracking) succeeds
(`r_auc_success`); and pooled over move indices without comparing moves of different indices
(`r_auc_within_move`, and over moves 2-3, where backtracks fire: `r_auc_within_moves_2_3`): the
pooled AUC mixes R's rise and fall with the move index into its reading of the moves. `moves()`
gives the run's moves one by one (the `audit_moves` option of `eval nav`).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from services.agent.environments.base import SubtaskOutcome
from services.agent.environments.mp3d_graph import Mp3dGraphEnvironment, NavEpisode
from services.agent.episode import EpisodeResult, StopReason
from services.agent.metrics import auc

R_CUTS = (0.05, 0.10, 0.15, 0.25)   # thresholds x whose firing share `own_by_step` reports
BACKTRACK_MOVES = (2, 3)             # the moves where R2R's backtracks fire (docs/experiments.md)


def attempt_spans(result: EpisodeResult) -> list[tuple[int, int]]:
    """(start, end) trajectory indices of each attempt's own moves (the walks back follow them)."""
    spans, at = [], 0
    for attempt in result.attempts:
        spans.append((at, at + attempt.actions))
        at += attempt.actions + attempt.walked_back
    return spans


@dataclass
class BacktrackAudit:
    backtracks: int = 0
    on_course: int = 0
    reasons: Counter[str] = field(default_factory=Counter)
    on_course_by_reason: Counter[str] = field(default_factory=Counter)
    walked_back: int = 0
    episodes: int = 0
    with_backtrack: int = 0
    recovered: int = 0           # failure without backtracking, success with it
    broken: int = 0              # success without, failure with
    both_success: int = 0
    both_failure: int = 0
    budget_with: int = 0         # episodes ending on the move budget, with / without backtracking
    budget_without: int = 0
    own_r: list[float] = field(default_factory=list)        # R after each move of the run without backtracking
    own_closer: list[bool] = field(default_factory=list)    # did that move bring the agent closer to the goal
    own_step: list[int] = field(default_factory=list)       # that move's 1-based index within its subtask
    own_progress: list[bool] = field(default_factory=list)  # after it, closer than at the subtask's start
    own_success: list[bool] = field(default_factory=list)   # the episode (without backtracking) succeeds
    own_where: list[tuple[str, str]] = field(default_factory=list)   # (instr_id, viewpoint after the move)
    by_step: Counter[int] = field(default_factory=Counter)              # backtracks fired on the n-th move
    on_course_by_step: Counter[int] = field(default_factory=Counter)
    by_order: Counter[int] = field(default_factory=Counter)             # the episode's k-th backtrack (4 = 4+)
    on_course_by_order: Counter[int] = field(default_factory=Counter)

    def add(self, episode: NavEpisode, env: Mp3dGraphEnvironment, with_bt: EpisodeResult,
            without_bt: EpisodeResult | None) -> None:
        self.episodes += 1
        graph = env.world.graph(episode.scan)
        goal = episode.path[-1]
        trajectory = with_bt.trajectory
        order = 0
        for attempt, (a, b) in zip(with_bt.attempts, attempt_spans(with_bt), strict=True):
            if attempt.outcome is not SubtaskOutcome.BACKTRACKED:
                continue
            reason = attempt.reason or ""
            self.backtracks += 1
            order = min(order + 1, 4)
            self.reasons[reason] += 1
            self.by_step[attempt.actions] += 1
            self.by_order[order] += 1
            self.walked_back += attempt.walked_back
            if graph.closer(trajectory[b], trajectory[a], goal):
                self.on_course += 1
                self.on_course_by_reason[reason] += 1
                self.on_course_by_step[attempt.actions] += 1
                self.on_course_by_order[order] += 1
        self.budget_with += with_bt.stopped_by is StopReason.BUDGET
        if without_bt is None:
            return
        self.budget_without += without_bt.stopped_by is StopReason.BUDGET
        path = without_bt.trajectory
        success = bool(without_bt.metrics["SR"])
        for attempt, (a, _) in zip(without_bt.attempts, attempt_spans(without_bt), strict=True):
            for i, r in enumerate(attempt.readings):
                self.own_r.append(r)
                self.own_step.append(i + 1)
                self.own_closer.append(graph.closer(path[a + i + 1], path[a + i], goal))
                self.own_progress.append(graph.closer(path[a + i + 1], path[a], goal))
                self.own_success.append(success)
                self.own_where.append((episode.instr_id, path[a + i + 1]))
        if with_bt.backtracks == 0:
            return
        self.with_backtrack += 1
        won, won_before = bool(with_bt.metrics["SR"]), bool(without_bt.metrics["SR"])
        if won and won_before:
            self.both_success += 1
        elif won:
            self.recovered += 1
        elif won_before:
            self.broken += 1
        else:
            self.both_failure += 1

    def as_dict(self, paired: bool) -> dict[str, Any]:
        out: dict[str, Any] = {
            "backtracks": self.backtracks, "on_course": self.on_course,
            "on_course_share": round(self.on_course / self.backtracks, 4) if self.backtracks else None,
            "reasons": dict(self.reasons), "on_course_by_reason": dict(self.on_course_by_reason),
            "walked_back_moves": self.walked_back, "episodes_on_budget": self.budget_with,
            "by_step": {str(n): {"backtracks": self.by_step[n], "on_course": self.on_course_by_step[n]}
                        for n in sorted(self.by_step)},
            "by_order": {("4+" if k == 4 else str(k)): {"backtracks": self.by_order[k],
                                                        "on_course": self.on_course_by_order[k]}
                         for k in sorted(self.by_order)},
        }
        if paired:
            out["paired"] = {
                "episodes": self.episodes, "episodes_with_backtracks": self.with_backtrack,
                "recovered": self.recovered, "broken": self.broken, "both_success": self.both_success,
                "both_failure": self.both_failure, "net": self.recovered - self.broken,
                "episodes_on_budget_without": self.budget_without,
                "own_moves": len(self.own_r),
                "own_closer_share": round(sum(self.own_closer) / len(self.own_r), 4) if self.own_r else None,
                "r_auc_own_closer_vs_not": auc(self.own_r, self.own_closer),
                "r_mean_own_closer": _mean(r for r, c in zip(self.own_r, self.own_closer, strict=True) if c),
                "r_mean_own_not": _mean(r for r, c in zip(self.own_r, self.own_closer, strict=True) if not c),
                "r_auc_within_move": _within_auc(self.own_step, self.own_r, self.own_closer),
                "r_auc_within_moves_2_3": _within_auc(self.own_step, self.own_r, self.own_closer,
                                                      BACKTRACK_MOVES),
                "own_by_step": self._own_by_step(),
            }
        return out

    def moves(self) -> list[dict[str, Any]]:
        """The run without backtracking's moves, one dict each, in order."""
        return [{"instr_id": who, "move": n, "viewpoint": vp, "r": round(r, 6), "closer": c,
                 "on_course": p, "success": ok}
                for n, r, c, p, ok, (who, vp) in zip(self.own_step, self.own_r, self.own_closer,
                                                     self.own_progress, self.own_success, self.own_where,
                                                     strict=True)]

    def _own_by_step(self) -> dict[str, dict[str, Any]]:
        """Per move index of a subtask (run without backtracking): moves, share closer, R's mean and
        the share of readings below each of R_CUTS."""
        readings: dict[int, list[tuple[float, bool, bool, bool]]] = {}
        for n, r, c, p, ok in zip(self.own_step, self.own_r, self.own_closer, self.own_progress, self.own_success,
                                  strict=True):
            readings.setdefault(n, []).append((r, c, p, ok))
        out: dict[str, dict[str, Any]] = {}
        for n in sorted(readings):
            rs, closer, on_course, success = (list(column) for column in zip(*readings[n], strict=True))
            out[str(n)] = {
                "moves": len(rs),
                "closer_share": round(sum(closer) / len(rs), 4),
                "r_mean": _mean(rs),
                "r_below": {f"{x:.2f}": round(sum(r < x for r in rs) / len(rs), 4) for x in R_CUTS},
                "r_auc": _round(auc(rs, closer)),
                "r_auc_on_course": _round(auc(rs, on_course)),
                "r_auc_success": _round(auc(rs, success)),
            }
        return out


def _within_auc(steps: list[int], scores: list[float], positive: list[bool],
                only: Iterable[int] | None = None) -> float | None:
    """R's AUC comparing only moves of the same index: each index's AUC weighted by its pairs
    (positives x negatives), i.e. the share of same-index (positive, negative) pairs ranked right."""
    keep = None if only is None else set(only)
    groups: dict[int, tuple[list[float], list[bool]]] = {}
    for n, s, p in zip(steps, scores, positive, strict=True):
        if keep is None or n in keep:
            group = groups.setdefault(n, ([], []))
            group[0].append(s)
            group[1].append(p)
    weighted = pairs = 0.0
    for ss, ps in groups.values():
        value = auc(ss, ps)
        if value is not None:
            n_pairs = sum(ps) * (len(ps) - sum(ps))
            weighted += value * n_pairs
            pairs += n_pairs
    return round(weighted / pairs, 4) if pairs else None


def _round(value: float | None) -> float | None:
    return None if value is None else round(value, 4)


def _mean(values: Iterable[float]) -> float | None:
    got = list(values)
    return round(sum(got) / len(got), 4) if got else None
