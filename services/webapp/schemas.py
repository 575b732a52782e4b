"""Request and response models of the web app's own routes (its OpenAPI document, docs/openapi-web.json).
The graph's answers travel in kg_api's own models (services.kg_api.schemas), the planner's in the
planner's (services.planner.schemas)."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, StringConstraints

from kg_schema.graph import Dataset
from services.kg_api.schemas import NOT_BLANK, JsonInt
from services.planner.schemas import Candidate, PlanMode, PolicyName, QueryText, Subtask


class ServiceState(BaseModel):
    url: str = Field(description="the service's base URL, as the web app calls it")
    ok: bool = Field(description="it answers and is ready")
    status: str = Field(description="ready, unavailable (not reachable) or not ready")
    detail: str = Field(description="what it said (its readiness checks), or why it could not be reached")


class StatusResponse(BaseModel):
    kg_api: ServiceState
    planner: ServiceState
    poll_s: float = Field(description="seconds the page waits before asking again while a service is unavailable")


class PlanRunRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"task": "put a clean apple in the fridge", "dataset": "alfred", "mode": "planS", "k": 5}]})

    task: QueryText = Field(description="the goal (D)")
    dataset: Dataset = Field(Dataset.ALFRED, description="the benchmark the goal is from")
    mode: PlanMode = Field(PlanMode.PLAN_S, description="planD: no graph; planS: the dataset's; planF: fused")
    k: JsonInt = Field(5, ge=1, le=50, description="similar subtasks retrieved per step (the size of L)")
    policy: PolicyName | None = Field(None, description="kg or llm; default the planner's")
    max_steps: JsonInt | None = Field(None, ge=1, le=100,
                                      description="most steps asked for (default EVENTKG_WEB_PLAN_MAX_STEPS)")


class PlanRunStep(BaseModel):
    i: int = Field(description="the step's position, from 0")
    subtask: Subtask | None = Field(description="the subtask planned (null: the planner said done)")
    candidates: list[Candidate] = Field(description="L: the retrieved knowledge the step was planned with")
    policy: str
    fallback: bool = Field(description="the LLM's answer was unusable and the best graph candidate was taken")
    fallback_reason: str | None = None
    latency_ms: float = Field(description="the planner's own time for the step")


class PlanRun(BaseModel):
    task: str
    dataset: Dataset
    mode: PlanMode
    steps: list[PlanRunStep] = Field(description="each planner answer in order; the last is the end when `done`")
    done: bool = Field(description="the planner said the plan is complete (else the step limit ended it)")
    grounding: dict[str, str | bool | None] | None = Field(
        None, description="ALFRED: the goal as the planner read it (its first answer's)")


FileName = Annotated[str, StringConstraints(strip_whitespace=True, min_length=1, max_length=300), NOT_BLANK]
SplitName = Annotated[str, StringConstraints(strip_whitespace=True, min_length=1, max_length=40), NOT_BLANK]
# The body of POST /v1/files: the file itself, as the page read it from disk.
FILE_BODY = {"requestBody": {"required": True, "description": "the file's bytes: eval nav --episodes, eval nav "
                             "--trajectories (JSON) or eval plan --plans (JSON lines) output, UTF-8, at most "
                             "EVENTKG_WEB_MAX_FILE_MB", "content": {"application/json": {"schema": {}}}}}
