"""The /v1 routes: retrieval and browsing. Each route only translates HTTP <-> the layers below."""

from __future__ import annotations

import json
from collections.abc import Awaitable, Callable
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Path, Query, Response
from fastapi.routing import APIRoute

from kg_schema.errors import NotFound
from kg_schema.graph import Dataset, concept_uid
from services.kg_api.deps import KEY_OPTIONAL, RuntimeDep, require_api_key
from services.kg_api.schemas import (
    BatchRetrieveRequest,
    BatchRetrieveResponse,
    ConceptEndsResponse,
    ConceptNextResponse,
    EventResponse,
    PlanPage,
    RetrieveRequest,
    RetrieveResponse,
    StartRequest,
    StartResponse,
    StatsResponse,
    TaskPage,
    TaskResponse,
)
from services.kg_api.stats import stats_response
from services.web import timing
from services.web.errors import ErrorResponse

_ERRORS: dict[int | str, dict[str, Any]] = {
    401: {"model": ErrorResponse, "description": "when the service sets EVENTKG_API_KEY: the key is missing or "
          "wrong (`WWW-Authenticate: Bearer`)"},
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
ConceptDataset = Annotated[Dataset, Query(description="the concept's dataset: keys are unique per dataset")]
MAX_TASK_PAGE = 5000
MAX_PLAN_PAGE = 25000
Split = Annotated[str, Query(min_length=1, max_length=40, pattern=r"^[A-Za-z0-9_-]+$",
                             description="the split the tasks were loaded from", examples=["train"])]


def _json(content: dict[str, Any]) -> Response:
    """A body written straight from the graph's rows, for the routes whose rows are already of their
    response model's shape (the query's own fields): FastAPI would otherwise turn the value into the
    model, validate it again and serialise it, three passes that cost most of /v1/plans (docs/planner.md)
    and a tenth of a millisecond per retrieval. The schema still documents the answer and the contract
    tests check every answer against it."""
    return Response(json.dumps(content, separators=(",", ":")), media_type="application/json")


@router.post("/retrieve", response_model=RetrieveResponse, tags=["retrieval"],
             summary="Top-k similar events and what followed them")
async def retrieve(request: RetrieveRequest, rt: RuntimeDep) -> Response:
    """The paper's L for the subtask just done: the k events most similar to `text` (the fused index,
    or with mode=separate the dataset's own index, so no other dataset's event is returned), each with
    its NEXT successors ordered by count."""
    with timing.span("handler"):
        (hits,) = await rt.retriever.retrieve([request])
    with timing.span("respond"):
        return _json({"hits": hits})


@router.post("/retrieve/batch", response_model=BatchRetrieveResponse, tags=["retrieval"],
             summary="Many retrievals in one request (one graph round trip)")
async def retrieve_batch(request: BatchRetrieveRequest, rt: RuntimeDep) -> Response:
    """Each query as in /v1/retrieve (each with its own k, mode, dataset); results in the same order."""
    return _json({"results": [{"hits": hits} for hits in await rt.retriever.retrieve(request.queries, batched=True)]})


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


After = Annotated[str | None, Query(
    max_length=2000, description="a position in uid order, normally the `next` of the previous page: the page "
    "holds the split's tasks whose uid sorts after it (any string is a position: one before the split's first uid "
    "gives the first page, one past its last an empty page); omit for the first page")]


async def _page_rows(read: Callable[[str, str, int], Awaitable[list[dict[str, Any]]]], dataset: Dataset,
                     split: str, after: str | None, limit: int) -> list[dict[str, Any]]:
    """Up to `limit` + 1 rows of a dataset's split after `after` (one more: is there a next page?).
    The uid prefix selects the split (uids are `<dataset>:<split>:<source id>`) and `after` is a
    position in the same order: every string is one, so a cursor is never refused (the schema says
    so, and a schema-valid value answered 422 would break the contract); 404 when the split holds no
    task at all."""
    prefix = f"{dataset.value}:{split}:"
    rows = await read(prefix, after or prefix, limit + 1)
    if not rows and after is None:
        raise NotFound(f"no {dataset.value} tasks in split {split!r}")
    return rows


@router.get("/tasks", response_model=TaskPage, responses=_NOT_FOUND, tags=["graph"],
            summary="A dataset's tasks, each with its whole chain of steps (paged)")
async def list_tasks(
    dataset: Annotated[Dataset, Query(description="the tasks' dataset")],
    split: Split, rt: RuntimeDep, after: After = None,
    limit: Annotated[int, Query(ge=1, le=MAX_TASK_PAGE, description="tasks per page")] = 1000,
) -> TaskPage:
    """Every task of a dataset's split in uid order, each with its task type, scene and ordered steps,
    every step with its own subgoal (action, args): the examples a planner learns from. Page with
    `after` = the previous page's `next` (null on the last page). `load` is the latest `(:Load)`:
    a consumer that sees it change knows the graph changed. 404 when the split holds no task.
    (GET /v1/plans is the same tasks with only what a plan model counts, and larger pages.)"""
    rows = await _page_rows(rt.store.task_page, dataset, split, after, limit)
    load = await rt.store.latest_load()
    tasks = [{**row["task"], "steps": row["chain"]} for row in rows[:limit]]
    return TaskPage.model_validate({"tasks": tasks, "next": tasks[-1]["uid"] if len(rows) > limit else None,
                                    "load": load})


@router.get("/plans", response_model=PlanPage, responses=_NOT_FOUND, tags=["graph"],
            summary="A dataset's tasks as plans: goal, type, scene and the steps' subgoals (paged)")
async def list_plans(
    dataset: Annotated[Dataset, Query(description="the tasks' dataset")],
    split: Split, rt: RuntimeDep, after: After = None,
    limit: Annotated[int, Query(ge=1, le=MAX_PLAN_PAGE, description="tasks per page")] = 5000,
) -> Response:
    """The tasks of GET /v1/tasks (same order, paging, `load` and 404) with only what a plan model
    counts: each task's uid, goal, task type, scene and its steps' subgoals, each `[action, arg, ...]`,
    in step order; steps without a subgoal (R2R, REVERIE) are left out. A planner reads the whole train split
    at start-up, so the page is light: no step texts or event uids, and it is written straight
    from the graph's rows (its schema is PlanPage; the rows are already of that shape)."""
    rows = await _page_rows(rt.store.plan_page, dataset, split, after, limit)
    page = {"plans": rows[:limit], "next": rows[limit - 1]["uid"] if len(rows) > limit else None,
            "load": await rt.store.latest_load()}
    return _json(page)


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
    dataset: ConceptDataset,
    rt: RuntimeDep, limit: Limit = 20,
) -> ConceptNextResponse:
    """Concepts are addressed by key + dataset (their uid is `<dataset>:c:<key>`), so a client that
    knows an event's `concept` and `dataset` needs no other lookup. Successors are ordered by count;
    `out_count` is the total, so count / out_count = probability."""
    row = await rt.store.concept_next(concept_uid(dataset, key), limit)
    if row is None:
        raise NotFound(f"no concept {key!r} in {dataset.value}")
    return ConceptNextResponse.model_validate(row)


@router.get("/concepts/{key:path}/ends", response_model=ConceptEndsResponse, responses=_NOT_FOUND,
            tags=["graph"], summary="What a concept looks like when it is done")
async def concept_ends(
    key: Annotated[str, Path(description="the concept's key, e.g. `GotoLocation countertop` (URL-encoded)",
                             examples=["GotoLocation countertop"])],
    dataset: ConceptDataset,
    rt: RuntimeDep,
) -> ConceptEndsResponse:
    """The object classes where the concept's steps end (ENDS_NEAR: count, and share of the steps whose end
    objects are known), and its duration distribution, pooled over all its events."""
    row = await rt.store.concept_ends(concept_uid(dataset, key))
    if row is None:
        raise NotFound(f"no concept {key!r} in {dataset.value}")
    return ConceptEndsResponse.model_validate(row)


@router.get("/stats", response_model=StatsResponse, tags=["graph"], summary="Graph counts, model, D_avg")
async def stats(rt: RuntimeDep) -> StatsResponse:
    """Node counts per label, relationship counts per type, the embedding model, and per dataset the
    mean subtasks per task and D_avg (mean primitive actions per subtask): from the latest Load record
    when it has them, else computed from the graph's STEP relationships; and the graph's provenance,
    every Load (dataset, split, status), which `eventkg eval plan` checks against the split it evaluates."""
    return await stats_response(rt.store, rt.settings.embedding_model, rt.dimension)


for _route in router.routes:  # every /v1 route: the key is an alternative, not a requirement (deps.KEY_OPTIONAL)
    if isinstance(_route, APIRoute):
        _route.openapi_extra = {**(_route.openapi_extra or {}), **KEY_OPTIONAL}
