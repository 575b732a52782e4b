"""The dynamic history backtracking rule (paper section 5.3) and its R training labels.

Per primitive action the small model reports S in {0, 1} (subtask done) and R in [0, 1] (probability
the subtask is going to be completed). The controller turns each (S, R) into a verdict:

- Priority 1, DONE: S = 1. Wins over anything R says (the paper: "S has higher priority if there is
  a conflict between S and R"), so S = 1 with R < x is DONE.
- Priority 2, BACKTRACK: R < x (strict; R == x is not failing), or R fell W times in a row. "Fell W
  times in a row" means the last W readings were each strictly lower than the reading before them
  (W consecutive decreases, so W + 1 readings within the subtask). A reading equal to or higher than
  the previous one ends the streak. There is no implicit baseline before the first reading: the
  first reading of a subtask can never be a decrease. When both conditions hold the reason is
  R_BELOW_THRESHOLD.
- Otherwise CONTINUE.

With backtracking disabled (the ablation) priority 2 is skipped: the controller only ever says
CONTINUE or DONE, and a failing subtask runs until its action budget ends.

`max_step` N (optional, not the paper's; None by default): priority 2 is judged only on the first
N readings of a subtask; later readings only CONTINUE or DONE (R trained on short annotated paths
says little about a long search; docs/experiments.md).

`by_move` (x_1, ..., x_k; optional, not the paper's; None by default): the threshold for a subtask's
n-th reading is x_n (x_k for every reading past the k-th) instead of x: R's level rises with the
move index on R2R (mean 0.55 on moves 1-3, 0.8 on moves 4-6), so one x is a different quantile on
each move (docs/experiments.md).

`reset()` starts a subtask (the first one, the next one after DONE, or the re-planned one after
BACKTRACK), clearing the reading history and the falling streak.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

from kg_schema.graph import Dataset
from services.agent.settings import AgentSettings


class Verdict(StrEnum):
    CONTINUE = "continue"
    DONE = "done"            # priority 1: advance, plan the next subtask
    BACKTRACK = "backtrack"  # priority 2: return to the subtask's start and re-plan it


class Reason(StrEnum):
    SUBTASK_DONE = "subtask_done"            # S = 1
    R_BELOW_THRESHOLD = "r_below_threshold"  # R < x
    R_FALLING = "r_falling"                  # W consecutive strict decreases of R


@dataclass(frozen=True)
class Decision:
    verdict: Verdict
    reason: Reason | None  # None for CONTINUE
    r: float
    falls: int             # the falling streak after this reading
    step: int              # 1-based index of this reading within the subtask


class BacktrackingController:
    """Stateful per subtask: call `reset()` at every subtask start, then `observe(s, r)` per action."""

    def __init__(self, window: int, threshold: float = 0.25, backtracking: bool = True,
                 max_step: int | None = None, by_move: Sequence[float] | None = None) -> None:
        if window < 1:
            raise ValueError(f"window W must be >= 1, got {window}")
        if not 0.0 <= threshold <= 1.0:
            raise ValueError(f"threshold x must be in [0, 1], got {threshold}")
        if max_step is not None and max_step < 1:
            raise ValueError(f"max_step must be >= 1, got {max_step}")
        if by_move is not None and (not by_move or not all(0.0 <= x <= 1.0 for x in by_move)):
            raise ValueError(f"per-move thresholds must be one or more numbers in [0, 1], got {by_move!r}")
        self.window = window
        self.threshold = threshold
        self.backtracking = backtracking
        self.max_step = max_step
        self.by_move = None if by_move is None else tuple(float(x) for x in by_move)
        self.reset()

    def threshold_at(self, step: int) -> float:
        """x for a subtask's `step`-th reading (1-based)."""
        if self.by_move is None:
            return self.threshold
        return self.by_move[min(step, len(self.by_move)) - 1]

    @classmethod
    def from_settings(cls, settings: AgentSettings, dataset: Dataset | str,
                      d_avg: float | None = None) -> BacktrackingController:
        """W from the settings for `dataset`; `d_avg` (e.g. from the knowledge service) overrides theirs."""
        return cls(window=settings.window(dataset, d_avg), threshold=settings.backtrack_threshold,
                   backtracking=settings.backtracking)

    def judging_s_only(self) -> BacktrackingController:
        """The same W and x with priority 2 off: S alone ends subtasks (a run without backtracking,
        or an episode past its backtrack limit)."""
        return BacktrackingController(self.window, self.threshold, backtracking=False)

    def reset(self) -> None:
        self._previous: float | None = None
        self._falls = 0
        self._steps = 0
        self._finished = False

    @property
    def falls(self) -> int:
        return self._falls

    def observe(self, s: int | bool, r: float) -> Decision:
        if self._finished:
            # The subtask already ended; feeding more readings means the loop forgot reset().
            raise RuntimeError("observe() after DONE/BACKTRACK without reset()")
        if s not in (0, 1):
            raise ValueError(f"S must be 0 or 1, got {s!r}")
        if not (isinstance(r, int | float) and math.isfinite(r) and 0.0 <= r <= 1.0):
            raise ValueError(f"R must be a number in [0, 1], got {r!r}")
        r = float(r)
        self._steps += 1
        self._falls = self._falls + 1 if self._previous is not None and r < self._previous else 0
        self._previous = r

        if s == 1:
            return self._finish(Verdict.DONE, Reason.SUBTASK_DONE, r)
        if self.backtracking and (self.max_step is None or self._steps <= self.max_step):
            if r < self.threshold_at(self._steps):
                return self._finish(Verdict.BACKTRACK, Reason.R_BELOW_THRESHOLD, r)
            if self._falls >= self.window:
                return self._finish(Verdict.BACKTRACK, Reason.R_FALLING, r)
        return Decision(Verdict.CONTINUE, None, r, self._falls, self._steps)

    def _finish(self, verdict: Verdict, reason: Reason, r: float) -> Decision:
        self._finished = True
        return Decision(verdict, reason, r, self._falls, self._steps)


R_START = 0.5


def r_labels(window: int, positive: bool) -> list[float]:
    """The paper's R training labels for a subtask of W actions: [R_1, ..., R_W].

    The paper calls the start value 0.5 both "R_1" and "R_0" and then writes R_i = R_1 + i/(2W)
    (positive) and R_i = R_0 - i/(2W) (negative), i <= W. Read consistently, 0.5 is the value before
    the first action and the label after the i-th action is 0.5 +- i/(2W), i = 1..W, so a positive
    trajectory ends at exactly 1 and a negative one at exactly 0. The start value itself labels no
    action and is not returned.
    """
    if window < 1:
        raise ValueError(f"window W must be >= 1, got {window}")
    sign = 1.0 if positive else -1.0
    return [R_START + sign * i / (2 * window) for i in range(1, window + 1)]
