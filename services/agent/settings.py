"""Settings of the agent loop and its backtracking controller (paper section 5.3)."""

from __future__ import annotations

import math
from functools import lru_cache

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from kg_schema.graph import Dataset
from kg_schema.paths import LOCAL_ENV_FILE

# Paper Table "average number of actions required for each subtask" and section 6 (W = multiplier x D_avg).
PAPER_D_AVG = {Dataset.R2R: 2.35, Dataset.REVERIE: 3.57, Dataset.ALFRED: 8.26}
PAPER_WINDOW_MULTIPLIER = {Dataset.R2R: 2.0, Dataset.REVERIE: 1.0, Dataset.ALFRED: 1.0}


def window_size(d_avg: float, multiplier: float = 1.0) -> int:
    """W = ceil(multiplier x D_avg), at least 1.

    Ceil, not round: D_avg is a mean, so a window of ceil(D_avg) readings still fits an average
    subtask and backtracks later rather than earlier. The tiny epsilon keeps products such as
    3 x 1.1 = 3.3000000000000003 or 2 x 1.5 = 3.0 from rounding up by float error.
    Paper values: R2R ceil(2 x 2.35) = 5, REVERIE ceil(3.57) = 4, ALFRED ceil(8.26) = 9.
    """
    if not (d_avg > 0 and multiplier > 0):
        raise ValueError(f"D_avg and multiplier must be positive, got {d_avg} and {multiplier}")
    return max(1, math.ceil(multiplier * d_avg - 1e-9))


class AgentSettings(BaseSettings):
    """`EVENTKG_*` variables of the agent. D_avg defaults are the paper's; callers that read the
    knowledge service's dataset statistics pass the measured D_avg to `window()` instead."""

    model_config = SettingsConfigDict(
        env_prefix="EVENTKG_", env_file=str(LOCAL_ENV_FILE), env_file_encoding="utf-8", extra="ignore"
    )

    backtracking: bool = Field(default=True, description="Enable priority 2 (re-plan a failing subtask)")
    backtrack_threshold: float = Field(default=0.25, ge=0.0, le=1.0, description="x: R < x means failing")
    backtrack_window: int | None = Field(
        default=None, ge=1, description="W given directly; overrides multiplier x D_avg when set")
    r2r_window_multiplier: float = Field(default=PAPER_WINDOW_MULTIPLIER[Dataset.R2R], gt=0)
    reverie_window_multiplier: float = Field(default=PAPER_WINDOW_MULTIPLIER[Dataset.REVERIE], gt=0)
    alfred_window_multiplier: float = Field(default=PAPER_WINDOW_MULTIPLIER[Dataset.ALFRED], gt=0)
    r2r_d_avg: float = Field(default=PAPER_D_AVG[Dataset.R2R], gt=0)  # D_avg
    reverie_d_avg: float = Field(default=PAPER_D_AVG[Dataset.REVERIE], gt=0)
    alfred_d_avg: float = Field(default=PAPER_D_AVG[Dataset.ALFRED], gt=0)
    max_subtasks: int = Field(default=50, ge=1, description="episode limit: executed subtasks incl. re-plans")
    max_actions: int = Field(default=1000, ge=1, description="episode limit: primitive actions")
    max_moves: int = Field(default=15, ge=1, description="navigation (Matterport3D graph): moves per episode")
    action_model: str = Field(
        default="heuristic", description="the navigation action model: heuristic, or the path of a checkpoint "
        "written by `eventkg train action-model` (services/agent/nav_model)")
    planner_url: str = Field(default="http://127.0.0.1:8300", description="the planner service the agent calls")
    kg_api_url: str = Field(default="http://127.0.0.1:8100", description="the knowledge service (D_avg from /v1/stats)")

    def window_multiplier(self, dataset: Dataset | str) -> float:
        return float(getattr(self, f"{Dataset(dataset).value}_window_multiplier"))

    def d_avg(self, dataset: Dataset | str) -> float:
        return float(getattr(self, f"{Dataset(dataset).value}_d_avg"))

    def window(self, dataset: Dataset | str, d_avg: float | None = None) -> int:
        """W for a dataset: the explicit `backtrack_window`, else ceil(multiplier x D_avg)."""
        if self.backtrack_window is not None:
            return self.backtrack_window
        return window_size(self.d_avg(dataset) if d_avg is None else d_avg, self.window_multiplier(dataset))



@lru_cache(maxsize=1)
def get_agent_settings() -> AgentSettings:
    return AgentSettings()
