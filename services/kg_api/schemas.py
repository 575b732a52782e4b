"""Request and response models of the knowledge service: the OpenAPI contract its clients use."""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Any, ClassVar, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    GetJsonSchemaHandler,
    StrictBool,
    StringConstraints,
    TypeAdapter,
    ValidationInfo,
    field_validator,
)
from pydantic.json_schema import JsonSchemaValue
from pydantic_core import CoreSchema

from kg_schema.graph import DURATION_CAP, ENDS_KEPT, Dataset

# The services strip surrounding whitespace before they count characters; the document says so with a
# pattern (some character that is not whitespace), or a blank text is valid by the schema and refused.
# Python's `\S` is `not str.isspace()`, the strip's own rule.
NOT_BLANK = Field(json_schema_extra={"pattern": r"\S"})
QueryText = Annotated[str, StringConstraints(strip_whitespace=True, min_length=1), NOT_BLANK]


def _not_bool_or_text(value: Any) -> Any:
    if isinstance(value, bool | str):
        raise ValueError("Input should be a valid integer")
    return value


#: A JSON Schema integer: 5 or 5.0, not `true` or "5" (which pydantic's lax int would take).
JsonInt = Annotated[int, BeforeValidator(_not_bool_or_text)]
#: The default of EVENTKG_MAX_TEXT_LENGTH: the longest query text the service accepts unless configured
#: otherwise (a runtime setting, so not in the static schema; the planner bounds its queries by it).
DEFAULT_MAX_TEXT_LENGTH = 1000

_SCORE = "Neo4j's cosine similarity score, (1 + cosine) / 2, in [0, 1]; higher is more similar"
_TEXT_LIMIT = f" (at most EVENTKG_MAX_TEXT_LENGTH characters, default {DEFAULT_MAX_TEXT_LENGTH})"


class Mode(StrEnum):
    FUSED = "fused"
    SEPARATE = "separate"


class _Model(BaseModel):
    """A request body: its integers are JsonInt and its booleans StrictBool (true or false, not 0 or
    "yes"), so it accepts exactly what its schema says."""

    model_config = ConfigDict(extra="forbid")


def _dataset_for_mode(value: Dataset | None, info: ValidationInfo) -> Dataset | None:
    """separate needs the dataset whose own index to search; fused searches all, so a dataset would
    be silently ignored: refuse it instead."""
    mode = info.data.get("mode")
    if mode == Mode.SEPARATE and value is None:
        raise ValueError("dataset is required when mode is 'separate'")
    if mode == Mode.FUSED and value is not None:
        raise ValueError("dataset is only used with mode 'separate' (fused searches every dataset)")
    return value


class _ShapedByMode(_Model):
    """A request whose `dataset` depends on `mode`. Requests are validated by the class itself (its
    `dataset` validator, so a 422 names `dataset`); its JSON schema is `oneOf` its two shapes, the
    fused one (no dataset) and the separate one (dataset required), so the contract states the rule too."""

    #: (fused shape, separate shape), set on the request class below its shapes' definitions.
    shapes: ClassVar[tuple[type[BaseModel], type[BaseModel]] | None] = None

    @classmethod
    def __get_pydantic_json_schema__(cls, core_schema: CoreSchema, handler: GetJsonSchemaHandler) -> JsonSchemaValue:
        shapes = cls.__dict__.get("shapes")  # the request class only: its shapes are plain objects
        if shapes is None:
            return handler(core_schema)
        union = handler(TypeAdapter(shapes[0] | shapes[1]).core_schema)
        extra: dict[str, Any] = dict(cls.model_config.get("json_schema_extra") or {})  # type: ignore[arg-type]
        return {"oneOf": union["anyOf"], "title": cls.__name__,
                "description": "mode `fused` (the default) without dataset, or mode `separate` with one", **extra}


_FUSED_DATASET = "not used with mode fused (fused searches every dataset); null or left out"


# ---- graph objects ---------------------------------------------------------------------------------

class EventRef(BaseModel):
    uid: str = Field(description="the event's id", examples=["alfred:e:3f1c0a9d2b7e4c51"])
    text: str = Field(description="the subtask, as most often written", examples=["pick up the apple"])
    dataset: Dataset = Field(description="the dataset the event was mined from")
    action: str | None = Field(default=None, description="ALFRED subgoal action (high_pddl)",
                               examples=["PickupObject"])
    args: list[str] | None = Field(default=None, description="ALFRED subgoal arguments", examples=[["apple"]])


class EventDetail(EventRef):
    norm: str = Field(description="normalised text the event is deduplicated on")
    concept: str | None = Field(default=None, description="key of the event's concept",
                                examples=["PickupObject apple"])
    frequency: int = Field(default=0, description="how many task steps are this event")


class Transition(BaseModel):
    event: EventRef
    count: int = Field(description="how many times the two events were consecutive subtasks", examples=[12])
    probability: float = Field(
        description="count / all NEXT counts out of the earlier event (for a predecessor: the "
        "probability that the predecessor is followed by this event)", examples=[0.4])


class TaskRef(BaseModel):
    uid: str = Field(description="the task's id", examples=["alfred:train:trial_T2019_a:0"])
    dataset: Dataset
    split: str = Field(examples=["train"])
    source_id: str = Field(description="the record's id in the source dataset")
    text: str = Field(description="the coarse instruction", examples=["put a clean apple in the fridge"])
    n_steps: int = Field(description="number of subtasks")


class TaskStep(BaseModel):
    """One (:Task)-[:STEP {i}]->(:Event) relationship: the subtask at position i of a task."""

    i: int = Field(description="position in the task's sequence, from 0")
    text: str = Field(description="the subtask as written in this task")
    event: EventRef


class ChainStep(BaseModel):
    """One step of a task's chain with the subgoal of that step (not the deduplicated event's)."""

    i: int = Field(description="position in the task's sequence, from 0")
    text: str = Field(description="the subtask as written in this task")
    action: str | None = Field(default=None, description="ALFRED subgoal action of this step",
                               examples=["PickupObject"])
    args: list[str] | None = Field(default=None, description="ALFRED subgoal args of this step", examples=[["apple"]])
    event: str = Field(description="uid of the step's event")


class ConceptRef(BaseModel):
    uid: str = Field(examples=["alfred:c:PickupObject apple"])
    dataset: Dataset
    key: str = Field(description="the conceptualised event", examples=["PickupObject apple"])
    action: str | None = None
    n_events: int | None = Field(default=None, description="events conceptualised as this concept")


class ConceptTransition(BaseModel):
    concept: ConceptRef
    count: int = Field(description="consecutive occurrences, aggregated over the concepts' events")
    probability: float = Field(description="count / all NEXT counts out of the source concept")


# ---- retrieval -------------------------------------------------------------------------------------

class RetrieveRequest(_ShapedByMode):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"text": "pick up the apple on the counter", "k": 5, "mode": "fused", "successors": 5},
        {"text": "walk into the kitchen", "k": 3, "mode": "separate", "dataset": "r2r"},
    ]})

    text: QueryText = Field(description="the subtask just done (T_i)" + _TEXT_LIMIT)
    k: JsonInt = Field(default=5, ge=1, le=50, description="how many similar events to return")
    mode: Mode = Field(default=Mode.FUSED, description="fused: every dataset's events; separate: one dataset's")
    dataset: Dataset | None = Field(
        default=None, validate_default=True, description="required with mode=separate, refused with fused")
    successors: JsonInt = Field(default=5, ge=0, le=100,
                                description="most NEXT successors returned per hit, by count")
    ends: StrictBool = Field(default=False, description="also return, per hit, what its concept ends near "
                       "(`Hit.ends`); null on every hit when false")

    _check_dataset = field_validator("dataset")(_dataset_for_mode)


class RetrieveFused(RetrieveRequest):
    model_config = ConfigDict(json_schema_extra={"examples": [{"text": "pick up the apple", "k": 5}]})

    mode: Literal[Mode.FUSED] = Field(default=Mode.FUSED, description="fused: every dataset's events")
    dataset: None = Field(default=None, description=_FUSED_DATASET)


class RetrieveSeparate(RetrieveRequest):
    model_config = ConfigDict(json_schema_extra={"examples": [
        {"text": "walk into the kitchen", "k": 3, "mode": "separate", "dataset": "r2r"}]})

    mode: Literal[Mode.SEPARATE] = Field(description="separate: one dataset's events")
    dataset: Dataset = Field(description="the dataset whose own index is searched")


RetrieveRequest.shapes = (RetrieveFused, RetrieveSeparate)


class EndObject(BaseModel):
    name: str = Field(description="an object class: ALFRED's object and receptacle names, REVERIE's box names",
                      examples=["sink"])
    count: int = Field(description="steps that end where this object is")
    share: float = Field(description="count / steps whose end objects are known (`known`)")


class EndsNear(BaseModel):
    """What an event or concept looks like when it is done, mined from the steps that are it."""

    concept: str | None = Field(description="the concept's key (for an event: its concept's)",
                                examples=["walk into kitchen"])
    known: int = Field(description="steps whose end objects are known: the shares' denominator")
    source: str | None = Field(description="where the end objects come from (null: not mined yet)",
                               examples=["reverie boxes at the aligned end viewpoint"])
    duration_mean: float | None = Field(
        description="mean actions per step (ALFRED primitive actions, R2R/REVERIE path edges)")
    duration_counts: list[int] = Field(
        description="steps per number of actions, from 0 (the last entry also counts longer steps, "
        f"from {DURATION_CAP} on)")
    objects: list[EndObject] = Field(description=f"the most frequent end objects (at most {ENDS_KEPT}), by count")


class Hit(BaseModel):
    event: EventRef
    score: float = Field(description=_SCORE, examples=[0.97])
    successors: list[Transition] = Field(description="what followed the event, by count (highest first)")
    ends: EndsNear | None = Field(default=None, description="with `ends: true`: what the event's concept ends "
                                  "near, pooled over all its events' steps")


class RetrieveResponse(BaseModel):
    hits: list[Hit] = Field(description="the k most similar events, most similar first")


class BatchRetrieveRequest(_Model):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"queries": [
        {"text": "pick up the apple", "k": 3},
        {"text": "go to the kitchen", "k": 3, "mode": "separate", "dataset": "reverie"},
    ]}]})

    queries: list[RetrieveRequest] = Field(min_length=1, max_length=256, description="1 to 256 queries")


class BatchRetrieveResponse(BaseModel):
    results: list[RetrieveResponse] = Field(description="one result per query, in the queries' order")


class StartRequest(_ShapedByMode):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"task": "put a clean apple in the fridge", "k": 5, "mode": "separate", "dataset": "alfred"},
    ]})

    task: QueryText = Field(description="the coarse instruction (D)" + _TEXT_LIMIT)
    k: JsonInt = Field(default=5, ge=1, le=50, description="how many similar tasks to return")
    mode: Mode = Field(default=Mode.FUSED, description="fused: every dataset's tasks; separate: one dataset's")
    dataset: Dataset | None = Field(
        default=None, validate_default=True, description="required with mode=separate, refused with fused")

    chains: StrictBool = Field(default=False, description="also return each similar task's whole chain of "
                               "steps, with its task type and scene (the kNN plan transfer)")

    _check_dataset = field_validator("dataset")(_dataset_for_mode)


class StartFused(StartRequest):
    model_config = ConfigDict(json_schema_extra={"examples": [{"task": "put a clean apple in the fridge", "k": 5}]})

    mode: Literal[Mode.FUSED] = Field(default=Mode.FUSED, description="fused: every dataset's tasks")
    dataset: None = Field(default=None, description=_FUSED_DATASET)


class StartSeparate(StartRequest):
    model_config = ConfigDict(json_schema_extra={"examples": [
        {"task": "put a clean apple in the fridge", "k": 5, "mode": "separate", "dataset": "alfred"}]})

    mode: Literal[Mode.SEPARATE] = Field(description="separate: one dataset's tasks")
    dataset: Dataset = Field(description="the dataset whose own index is searched")


StartRequest.shapes = (StartFused, StartSeparate)


class StartHit(BaseModel):
    task: TaskRef
    score: float = Field(description=_SCORE)
    first: TaskStep | None = Field(description="the task's first subtask (STEP i = 0)")
    task_type: str | None = Field(default=None, description="ALFRED task type (with chains=true)")
    scene: str | None = Field(default=None, description="ALFRED scene, FloorPlan<n> (with chains=true)")
    chain: list[ChainStep] | None = Field(default=None, description="with chains=true: every step, in order")


class StartResponse(BaseModel):
    hits: list[StartHit] = Field(description="the k most similar tasks, most similar first")


# ---- browsing --------------------------------------------------------------------------------------

class EventResponse(BaseModel):
    event: EventDetail
    successors: list[Transition] = Field(description="NEXT out of the event, by count (highest first)")
    predecessors: list[Transition] = Field(description="NEXT into the event, by count (highest first)")
    ends: EndsNear = Field(description="what this event's own steps end near")


class TaskDetail(TaskRef):
    scan: str | None = Field(default=None, description="Matterport3D scan (R2R, REVERIE)")
    task_type: str | None = Field(default=None, description="ALFRED task type")
    scene: str | None = Field(default=None, description="ALFRED scene, FloorPlan<n> (from the task folder name)")


class TaskResponse(BaseModel):
    task: TaskDetail
    steps: list[TaskStep] = Field(description="the ordered subtasks (STEP i = 0, 1, ...)")


class TaskChain(TaskDetail):
    steps: list[ChainStep] = Field(description="the ordered steps (STEP i = 0, 1, ...), each with its own subgoal")


class LoadRef(BaseModel):
    """One `(:Load)`: what a build read. The latest one tells a consumer whether what it learnt is stale;
    all of them are the graph's provenance."""

    uid: str = Field(description="the load's id (`<dataset>:<split>:<started at>`)")
    dataset: str | None = Field(default=None, description="the dataset it loaded")
    split: str | None = Field(default=None, description="the split it loaded")
    status: str | None = Field(default=None, description="its status (running, complete, failed)")
    finished_at: str | None = Field(default=None, description="when it finished (ISO 8601), null while running")
    environments: list[str] | None = Field(
        default=None, description="the environments its tasks come from: ALFRED floor plans (FloorPlan<n>), "
        "Matterport3D scans (R2R, REVERIE); null for a load that did not record them")


class TaskPage(BaseModel):
    tasks: list[TaskChain] = Field(description="tasks of the dataset and split in uid order, each with its chain")
    next: str | None = Field(description="pass as `after` for the next page; null on the last page")
    load: LoadRef | None = Field(description="the latest load of the graph (null in a graph without Load records)")


class TaskPlan(BaseModel):
    """A task as a plan model counts it: the goal, its type and scene, the steps' subgoals in order."""

    uid: str = Field(description="the task's id")
    text: str = Field(description="the coarse instruction")
    task_type: str | None = Field(default=None, description="ALFRED task type")
    scene: str | None = Field(default=None, description="ALFRED scene, FloorPlan<n>")
    plan: list[list[str]] = Field(description="each step's own subgoal as [action, arg, ...], in step order "
                                  "(steps without one left out)",
                                  examples=[[["GotoLocation", "countertop"], ["PickupObject", "apple"]]])


class PlanPage(BaseModel):
    plans: list[TaskPlan] = Field(description="tasks of the dataset and split in uid order")
    next: str | None = Field(description="pass as `after` for the next page; null on the last page")
    load: LoadRef | None = Field(description="the latest load of the graph (null in a graph without Load records)")


class ConceptEndsResponse(BaseModel):
    concept: ConceptRef
    ends: EndsNear = Field(description="what the concept ends near, pooled over all its events' steps")


class ConceptNextResponse(BaseModel):
    concept: ConceptRef
    out_count: int = Field(description="sum of the counts of all NEXT out of the concept")
    successors: list[ConceptTransition] = Field(description="NEXT out of the concept, by count")


class ModelInfo(BaseModel):
    name: str = Field(description="the configured embedding model")
    dimension: int = Field(description="its embedding dimension")
    index_dimension: int | None = Field(default=None, description="dimension of the fused event vector index")
    graph_model: str | None = Field(default=None, description="model the latest load embedded with")


class DatasetStats(BaseModel):
    tasks: int
    events: int
    mean_steps: float | None = Field(default=None, description="mean subtasks per task")
    d_avg: float | None = Field(default=None, description="D_avg: mean primitive actions per subtask")
    source: str = Field(description="'load' (from the latest Load record) or 'graph' (computed)")


class StatsResponse(BaseModel):
    labels: dict[str, int] = Field(description="node count per label")
    relationships: dict[str, int] = Field(description="relationship count per type (NEXT split by node kind)")
    model: ModelInfo
    datasets: dict[str, DatasetStats]
    loads: list[LoadRef] = Field(default_factory=list,
                                 description="the graph's provenance: every (:Load), newest first")
