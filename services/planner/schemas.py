"""Request and response models of the planner: the OpenAPI contract of /v1/plan/*."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, StringConstraints

from kg_schema.graph import Dataset
from kg_schema.modes import PlanMode
from services.kg_api.schemas import DEFAULT_MAX_TEXT_LENGTH, NOT_BLANK, JsonInt
from services.planner.settings import PolicyName

Text = Annotated[str, StringConstraints(strip_whitespace=True, min_length=1, max_length=2000), NOT_BLANK]
# The task and the subtasks become kg_api queries: no longer than kg_api accepts by default, so a
# request valid by this schema is not refused by kg_api (a kg_api configured shorter still is: a 422).
QueryText = Annotated[str, StringConstraints(strip_whitespace=True, min_length=1,
                                             max_length=DEFAULT_MAX_TEXT_LENGTH), NOT_BLANK]
SceneId = Annotated[str, StringConstraints(strip_whitespace=True, min_length=1, max_length=100), NOT_BLANK]


class Subtask(BaseModel):
    model_config = ConfigDict(extra="forbid")

    text: QueryText = Field(description="the subtask in words", examples=["pick up the apple"])
    action: str | None = Field(None, description="ALFRED subgoal action", examples=["PickupObject"])
    args: list[str] | None = Field(None, description="ALFRED subgoal args (lower case)", examples=[["apple"]])


class PlanRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{
        "task": "put a clean apple in the fridge", "history": [
            {"text": "go to the counter", "action": "GotoLocation", "args": ["countertop"]}],
        "mode": "planS", "dataset": "alfred", "k": 5, "policy": "kg"}]})

    task: QueryText = Field(description="D: the coarse instruction")
    caption: Text | None = Field(None, description="V: a caption of the current view")
    history: list[Subtask] = Field(default_factory=list, max_length=100,
                                   description="H: subtasks done, in order")
    last_subtask: Subtask | None = Field(
        None, description="the subtask just done, the retrieval query (default: the last of history)")
    mode: PlanMode = Field(PlanMode.PLAN_F, description="planD: no graph; planS: the dataset's; planF: fused")
    dataset: Dataset = Field(Dataset.ALFRED, description="the benchmark the task is from; planS retrieves "
                             "from its graph only; ALFRED answers carry (action, args)")
    k: JsonInt = Field(5, ge=1, le=50, description="similar subtasks retrieved (the size of L)")
    policy: PolicyName | None = Field(None, description="kg (no LLM) or llm; default EVENTKG_DEFAULT_POLICY")
    scene: SceneId | None = Field(
        None, description="the environment's scene id (ALFRED `scene.floor_plan`), for scene-conditioned "
        "priors; leave it out for scene-independent planning", examples=["FloorPlan23"])

    @property
    def query(self) -> Subtask | None:
        return self.last_subtask or (self.history[-1] if self.history else None)


class ReplanRequest(PlanRequest):
    model_config = ConfigDict(extra="forbid")

    failed_subtask: Subtask = Field(description="the subtask that was judged failing")
    earlier_failures: list[Subtask] = Field(
        default_factory=list, max_length=50,
        description="subtasks that already failed at this same step before `failed_subtask` (none is proposed again)")
    reason: Annotated[str, StringConstraints(strip_whitespace=True, min_length=1, max_length=200),
                      NOT_BLANK] = Field(
        description="why it failed (a backtracking Reason, e.g. r_below_threshold)")


class Candidate(BaseModel):
    """One member of L: a subtask that followed something similar to the query."""

    text: str
    action: str | None = None
    args: list[str] | None = None
    score: float = Field(description="similarity-weighted NEXT count share among the candidates, in [0, 1]")
    count: int = Field(description="NEXT count summed over the similar events it followed (start: tasks)")
    via: str = Field(description="the most similar retrieved subtask (or task) it followed")
    similarity: float = Field(description="that subtask's (or task's) similarity score")
    dataset: Dataset


class PlanResponse(BaseModel):
    subtask: Subtask | None = Field(description="the next subtask; null when done")
    done: bool = Field(description="the task is complete (no further subtask)")
    candidates: list[Candidate] = Field(description="L: the retrieved subtasks the plan was made with")
    policy: str = Field(description="the policy that planned it: kg or llm")
    mode: PlanMode
    fallback: bool = Field(False, description="the LLM's answer was unusable twice (or it was unreachable): "
                           "the best graph candidate was used instead")
    fallback_reason: str | None = None
    latency_ms: float = Field(description="time spent planning this answer, knowledge-service calls included")
    grounding: dict[str, str | bool | None] | None = Field(
        None, description="ALFRED: the goal as the planner read it (task type, object, receptacle, ...)")

