"""The /v1 routes: retrieval and browsing. Each route only translates HTTP <-> the layers below."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Path, Query

from kg_schema.errors import NotFound
from kg_schema.graph import Dataset, concept_uid
from services.kg_api.deps import RuntimeDep, require_api_key
from services.kg_api.schemas import (
    BatchRetrieveRequest,
    BatchRetrieveResponse,
    ConceptNextResponse,
    EventResponse,
    RetrieveRequest,
    RetrieveResponse,
    StartRequest,
    StartResponse,
    StatsResponse,
    TaskResponse,
)
from services.kg_api.stats import stats_response
from services.web.errors import ErrorResponse

_ERRORS: dict[int | str, dict[str, Any]] = {
    401: {"model": ErrorResponse, "description": "API key required (when EVENTKG_API_KEY is set)"},
    422: {"model": ErrorResponse, "description": "invalid input; `error.fields` names each field"},
    503: {"model": ErrorResponse, "description": "Neo4j unavailable; retry after the Retry-After seconds",
          "headers": {"Retry-After": {"description": "seconds to wait before retrying",
                                      "schema": {"type": "integer"}}}},
}
_NOT_FOUND: dict[int | str, dict[str, Any]] = {404: {"model": ErrorResponse, "description": "no such node"}}

# The prefix lives on the router (not on include_router) so each route's own path, the label of its
# metrics, is the full template.
router = APIRouter(prefix="/v1", responses=_ERRORS, dependencies=[Depends(require_api_key)])

_TASK_UID = "alfred:train:pick_and_place_simple-Apple-None-Fridge-1/trial_T20190908_000000_000000/ann0"
Limit = Annotated[int, Query(ge=1, le=1000, description="most neighbours returned per direction, by count")]


@router.post("/retrieve", response_model=RetrieveResponse, tags=["retrieval"],
             summary="Top-k similar events and what followed them")
async def retrieve(request: RetrieveRequest, rt: RuntimeDep) -> RetrieveResponse:
    """The paper's L for the subtask just done: the k events most similar to `text` (the fused index,
    or with mode=separate the dataset's own index, so no other dataset's event is returned), each with
    its NEXT successors ordered by count."""
    (result,) = await rt.retriever.retrieve([request])
    return result


@router.post("/retrieve/batch", response_model=BatchRetrieveResponse, tags=["retrieval"],
             summary="Many retrievals in one request (one graph round trip)")
async def retrieve_batch(request: BatchRetrieveRequest, rt: RuntimeDep) -> BatchRetrieveResponse:
    """Each query as in /v1/retrieve (each with its own k, mode, dataset); results in the same order."""
    return BatchRetrieveResponse(results=await rt.retriever.retrieve(request.queries, batched=True))


@router.post("/retrieve/start", response_model=StartResponse, tags=["retrieval"],
             summary="Similar coarse tasks and their first subtasks")
async def retrieve_start(request: StartRequest, rt: RuntimeDep) -> StartResponse:
    """At the start of a task (no subtask done yet): the k tasks whose coarse instruction is most
    similar to `task`, each with its first subtask (STEP i = 0)."""
    return await rt.retriever.start(request)


@router.get("/events/{uid:path}", response_model=EventResponse, responses=_NOT_FOUND, tags=["graph"],
            summary="One event with its successors and predecessors")
async def get_event(
    uid: Annotated[str, Path(description="event uid", examples=["alfred:e:3f1c0a9d2b7e4c51"])],
    rt: RuntimeDep, limit: Limit = 20,
) -> EventResponse:
    row = await rt.store.event(uid, limit)
    if row is None:
        raise NotFound(f"no event with uid {uid!r}")
    return EventResponse.model_validate(row)


@router.get("/tasks/{uid:path}", response_model=TaskResponse, responses=_NOT_FOUND, tags=["graph"],
            summary="One task with its ordered subtasks")
async def get_task(uid: Annotated[str, Path(description="task uid", examples=[_TASK_UID])],
                   rt: RuntimeDep) -> TaskResponse:
    row = await rt.store.task(uid)
    if row is None:
        raise NotFound(f"no task with uid {uid!r}")
    return TaskResponse.model_validate(row)


@router.get("/concepts/{key:path}/next", response_model=ConceptNextResponse, responses=_NOT_FOUND,
            tags=["graph"], summary="The conceptualised successor distribution")
async def concept_next(
    key: Annotated[str, Path(description="the concept's key, e.g. `PickupObject apple` (URL-encoded)",
                             examples=["PickupObject apple"])],
    dataset: Annotated[Dataset, Query(description="the concept's dataset: keys are unique per dataset")],
    rt: RuntimeDep, limit: Limit = 20,
) -> ConceptNextResponse:
    """Concepts are addressed by key + dataset (their uid is `<dataset>:c:<key>`), so a client that
    knows an event's `concept` and `dataset` needs no other lookup. Successors are ordered by count;
    `out_count` is the total, so count / out_count = probability."""
    row = await rt.store.concept_next(concept_uid(dataset, key), limit)
    if row is None:
        raise NotFound(f"no concept {key!r} in {dataset.value}")
    return ConceptNextResponse.model_validate(row)


@router.get("/stats", response_model=StatsResponse, tags=["graph"], summary="Graph counts, model, D_avg")
async def stats(rt: RuntimeDep) -> StatsResponse:
    """Node counts per label, relationship counts per type, the embedding model, and per dataset the
    mean subtasks per task and D_avg (mean primitive actions per subtask): from the latest Load record
    when it has them, else computed from the graph's STEP relationships; and the graph's provenance,
    every Load (dataset, split, status), which `eventkg eval plan` checks against the split it evaluates."""
    return await stats_response(rt.store, rt.settings.embedding_model, rt.dimension)
