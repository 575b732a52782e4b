"""What the navigation agent does, as one typed configuration (`NavAgentConfig`).

The backtracking rule and its parts, where a backtrack returns to, the end-of-episode rewind, when
a learned model may stop, and how an ensemble's members are combined. `eventkg eval nav` reads it
from its options, a TOML file (`--config`) or a named preset (`--preset`, evaluation/presets/nav);
its JSON output records the whole configuration it ran. Bad combinations are refused here, once.
"""

from __future__ import annotations

from enum import StrEnum

from pydantic import BaseModel, ConfigDict, Field, model_validator

from kg_schema.errors import BadInput
from services.agent.environments.mp3d_navigation import Retry, Rewind


class BacktrackRuleName(StrEnum):
    PAPER = "paper"          # R judged on every move, retry from the subtask's start, no limit
    CAUTIOUS = "cautious"    # R judged on a subtask's first 2 moves, one backtrack, start-unvisited retry


class Combine(StrEnum):
    """How an ensemble's members' S or R are combined (services.agent.nav_model.model)."""

    MEAN = "mean"
    MIN = "min"
    MEDIAN = "median"
    MAX = "max"
    MEAN_STD = "mean-std"
    MEAN_AGREE = "mean-agree"


class RReading(StrEnum):
    """What the backtracking rule reads as R from a learned model."""

    HEAD = "head"        # its R head (the paper's)
    POLICY = "policy"    # the policy's probability of the move it made
    BACK = "back"        # one less the policy's probability of going back where it came from


# The options that act only through the backtracking rule, with their defaults.
_BACKTRACKING_ONLY = ("threshold", "threshold_by_move", "retry", "least_sure_below", "restore_heading",
                      "backtrack_rule", "backtrack_max_step", "max_backtracks", "r_reading", "ensemble_r")


class NavAgentConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    backtrack: bool = Field(default=False,
                            description="the backtracking controller's priority 2 (re-plan a failing subtask)")
    threshold: float | None = Field(default=None, ge=0.0, le=1.0,
                                    description="x: R < x means failing (None: EVENTKG_BACKTRACK_THRESHOLD, 0.25)")
    threshold_by_move: tuple[float, ...] | None = Field(
        default=None, description="one x per move of a subtask (the last for later moves) instead of one x")
    backtrack_rule: BacktrackRuleName | None = Field(
        default=None, description="None: cautious for a learned model on REVERIE, else the paper's")
    retry: Retry | None = Field(default=None, description="where a backtrack returns to (None: the rule's)")
    least_sure_below: float | None = Field(
        default=None, ge=0.0, le=1.0, description="least-sure retry: go there only below this margin, else the start")
    restore_heading: bool = Field(default=False,
                                  description="after a walk back, face the way the agent first faced there")
    backtrack_max_step: int | None = Field(default=None, ge=1,
                                           description="judge R only on a subtask's first N moves (None: the rule's)")
    max_backtracks: int | None = Field(default=None, ge=0, description="backtracks per episode (None: the rule's)")
    walk_back_in_budget: bool = Field(default=False,
                                      description="a walk back spends the move budget (default: it counts in TL only)")
    rewind: Rewind = Field(default=Rewind.OFF, description="end-of-episode rewind (not the paper's)")
    done_needs_target: bool | None = Field(
        default=None, description="learned models stop only with the target named around (None: on for REVERIE)")
    ensemble_r: Combine = Field(default=Combine.MEAN, description="an ensemble's R")
    ensemble_s: Combine = Field(default=Combine.MEAN, description="an ensemble's S")
    r_reading: RReading = Field(default=RReading.HEAD, description="what the backtracking rule reads as R")
    max_moves: int | None = Field(default=None, ge=1, description="moves per episode (None: EVENTKG_MAX_MOVES, 15)")
    k: int = Field(default=5, ge=1, le=100, description="similar subtasks the planner retrieves per step")
    end_weight: float = Field(default=0.0, ge=0.0, le=10.0,
                              description="weight of the graph's expected end objects of the current subtask on "
                              "each move and STOP (planS / planF only; 0: off)")

    @model_validator(mode="after")
    def _coherent(self) -> NavAgentConfig:
        if self.least_sure_below is not None and self.retry is not Retry.LEAST_SURE:
            raise BadInput(f"least_sure_below needs retry {Retry.LEAST_SURE.value}, not {self.retry}")
        if self.threshold_by_move is not None:
            if self.threshold is not None:
                raise BadInput("give threshold or threshold_by_move, not both")
            if not self.threshold_by_move or not all(0.0 <= x <= 1.0 for x in self.threshold_by_move):
                raise BadInput(f"threshold_by_move must be one or more numbers in [0, 1], got {self.threshold_by_move}")
        if self.rewind is not Rewind.OFF and self.walk_back_in_budget:
            raise BadInput("rewind walks back when the move budget may be spent: it needs walk_back_in_budget false")
        if not self.backtrack and (given := self.backtracking_options()):
            acts = "acts" if len(given) == 1 else "act"
            raise BadInput(f"{', '.join(given)} {acts} only on backtracking, which is off: turn backtrack on too")
        if self.r_reading is not RReading.HEAD and self.ensemble_r is not Combine.MEAN:
            raise BadInput(f"ensemble_r combines the members' R heads, which r_reading {self.r_reading} does "
                           "not read: give one of them")
        return self

    def backtracking_options(self) -> list[str]:
        """The options set away from their defaults that act only through the backtracking rule."""
        defaults = NavAgentConfig.model_fields
        return [name for name in _BACKTRACKING_ONLY if getattr(self, name) != defaults[name].default]
