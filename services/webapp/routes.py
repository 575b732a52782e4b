"""The web app's routes: the page's API under /v1 (the graph through kg_api, plans through the planner,
the files and the scans' graphs), /healthz and /readyz. Every call to kg_api and the planner goes
through their Python clients over HTTP."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, Path, Query, Request
from fastapi.responses import JSONResponse, Response
from starlette.concurrency import run_in_threadpool

from kg_schema.errors import NotFound, StoreUnavailable
from kg_schema.graph import Dataset
from services.kg_api.client import AsyncKgApiClient
from services.kg_api.schemas import (
    ConceptNextResponse,
    EventResponse,
    RetrieveRequest,
    RetrieveResponse,
    StartRequest,
    StartResponse,
)
from services.planner.client import AsyncPlannerClient
from services.planner.schemas import PlanRequest, Subtask
from services.web.errors import ErrorResponse
from services.web.health import Health, Readiness
from services.web.http_client import ServiceError
from services.webapp.files import BadFile, OpenedFile, open_file
from services.webapp.scans import ScanView, UnknownScan, scan_view
from services.webapp.schemas import (
    FILE_BODY,
    FileName,
    PlanRun,
    PlanRunRequest,
    PlanRunStep,
    ServiceState,
    SplitName,
    StatusResponse,
)
from services.webapp.settings import WebSettings
from services.webapp.workspace import Workspace

_ERRORS: dict[int | str, dict[str, Any]] = {
    422: {"model": ErrorResponse, "description": "invalid input, or a file that cannot be read (`bad_file`: the "
          "message names the file and the record)"},
    502: {"model": ErrorResponse, "description": "kg_api or the planner answered with an error"},
    503: {"model": ErrorResponse, "description": "kg_api (`kg_api_unavailable`: knowledge service unavailable) or "
          "the planner (`planner_unavailable`) cannot be reached; retry after the Retry-After seconds"},
}
_NOT_FOUND: dict[int | str, dict[str, Any]] = {404: {"model": ErrorResponse, "description": "unknown"}}


def _from_state(name: str) -> Callable[[Request], Any]:
    """A dependency: what the lifespan put on the app's state under `name`."""
    def get(request: Request) -> Any:
        return getattr(request.app.state, name)
    return get


KgDep = Annotated[AsyncKgApiClient, Depends(_from_state("kg"))]
PlannerDep = Annotated[AsyncPlannerClient, Depends(_from_state("planner"))]
SettingsDep = Annotated[WebSettings, Depends(_from_state("settings"))]
WorkspaceDep = Annotated[Workspace, Depends(_from_state("workspace"))]

graph = APIRouter(prefix="/v1", tags=["graph"], responses=_ERRORS)
planning = APIRouter(prefix="/v1", tags=["planning"], responses=_ERRORS)
episodes = APIRouter(prefix="/v1", tags=["episodes"], responses=_ERRORS)
ops = APIRouter(tags=["operations"])


@graph.post("/retrieve", response_model=RetrieveResponse, summary="Similar subtasks and what followed them")
async def retrieve(request: RetrieveRequest, kg: KgDep) -> RetrieveResponse:
    """kg_api's POST /v1/retrieve: the k events most similar to the text, with their NEXT successors."""
    dataset = request.dataset.value if request.dataset is not None else None
    return await kg.retrieve(request.text, k=request.k, mode=request.mode.value, dataset=dataset,
                             successors=request.successors)


@graph.post("/retrieve/start", response_model=StartResponse, summary="Similar tasks and their first subtasks")
async def retrieve_start(request: StartRequest, kg: KgDep) -> StartResponse:
    """kg_api's POST /v1/retrieve/start: the k tasks most similar to a coarse instruction."""
    dataset = request.dataset.value if request.dataset is not None else None
    return await kg.retrieve_start(request.task, k=request.k, mode=request.mode.value, dataset=dataset)


@graph.get("/events/{uid:path}", response_model=EventResponse, responses=_NOT_FOUND,
           summary="An event, its successors and predecessors")
async def event(uid: Annotated[str, Path(description="the event's uid")], kg: KgDep,
                limit: Annotated[int, Query(ge=1, le=100, description="most successors and predecessors")] = 20,
                ) -> EventResponse:
    return await kg.event(uid, limit=limit)


@graph.get("/concepts/{key:path}/next", response_model=ConceptNextResponse, responses=_NOT_FOUND,
           summary="What follows a concept")
async def concept_next(key: Annotated[str, Path(description="the concept's key, e.g. `PickupObject apple`")],
                       kg: KgDep, dataset: Annotated[Dataset, Query(description="the concept's dataset")],
                       limit: Annotated[int, Query(ge=1, le=100, description="most successors")] = 20,
                       ) -> ConceptNextResponse:
    """kg_api's GET /v1/concepts/{key}/next: the concept's NEXT successors with counts."""
    return await kg.concept_next(key, dataset.value, limit=limit)


@planning.post("/plan", response_model=PlanRun, summary="A goal's whole plan, step by step")
async def plan(request: PlanRunRequest, planner: PlannerDep, settings: SettingsDep) -> PlanRun:
    """POST /v1/plan/next of the planner, step after step (each with the subtasks done so far), until it
    says done or `max_steps`; every step with the knowledge (L) it was planned with."""
    limit = request.max_steps or settings.web_plan_max_steps
    asked: dict[str, Any] = {"task": request.task, "dataset": request.dataset, "mode": request.mode, "k": request.k}
    if request.policy is not None:
        asked["policy"] = request.policy
    history: list[Subtask] = []
    steps: list[PlanRunStep] = []
    grounding = None
    for i in range(limit):
        answer = await planner.next(PlanRequest(**asked, history=list(history)))
        grounding = grounding or answer.grounding
        steps.append(PlanRunStep(i=i, subtask=answer.subtask, candidates=answer.candidates, policy=answer.policy,
                                 fallback=answer.fallback, fallback_reason=answer.fallback_reason,
                                 latency_ms=answer.latency_ms))
        if answer.done or answer.subtask is None:
            return PlanRun(task=request.task, dataset=request.dataset, mode=request.mode, steps=steps, done=True,
                           grounding=grounding)
        history.append(answer.subtask)
    return PlanRun(task=request.task, dataset=request.dataset, mode=request.mode, steps=steps, done=False,
                   grounding=grounding)


@episodes.post("/files", response_model=OpenedFile, summary="Open an episodes, trajectories or plans file",
               openapi_extra=FILE_BODY)
async def open_a_file(
        request: Request, workspace: WorkspaceDep, settings: SettingsDep,
        name: Annotated[FileName, Query(description="the file's name (shown, and named in errors)")],
        dataset: Annotated[Literal["r2r", "reverie"] | None, Query(description="a trajectories file's dataset")] = None,
        split: Annotated[SplitName | None, Query(description="a trajectories file's split (val_seen, ...)")] = None,
        records: Annotated[bool, Query(description="send an episodes file's records back; false: the caller holds "
                                       "the file, only check it (`episodes` is then null)")] = True,
) -> Response:
    """The file's records, checked one by one (docs/web.md): `eval nav --episodes` as written,
    `eval nav --trajectories` joined with its split's gold paths and scored again, `eval plan --plans`
    with each plan's first divergence from the gold one."""
    content = await request.body()
    size_mb = len(content) / 1e6
    if size_mb > settings.web_max_file_mb:
        raise BadFile(name, f"the file is {size_mb:.1f} MB, more than EVENTKG_WEB_MAX_FILE_MB "
                      f"({settings.web_max_file_mb:g}) allows")
    opened = await run_in_threadpool(open_file, name, content, workspace.world, workspace.split_episodes, dataset,
                                     split)
    if not records and opened.kind == "episodes":
        opened.episodes = None
    # Built and checked record by record already: written as it is, without FastAPI validating the whole
    # answer again (more than half the time of a 1,000-episode file; docs/web.md).
    return Response(opened.model_dump_json(), media_type="application/json")


@episodes.get("/scans/{scan}", response_model=ScanView, responses=_NOT_FOUND,
              summary="A scan's navigation graph, by floor")
def scan(scan: Annotated[str, Path(description="the Matterport3D scan id", pattern=r"^[A-Za-z0-9]+$",
                                   max_length=64)],
         workspace: WorkspaceDep) -> ScanView:
    """The included viewpoints (x, y top-down; the floor by the rule of docs/web.md) and navigable edges."""
    try:
        return workspace.scan(scan, scan_view)
    except UnknownScan as exc:
        raise NotFound(str(exc)) from None


async def _state(client: AsyncKgApiClient | AsyncPlannerClient) -> ServiceState:
    try:
        ready: Readiness = await client.ready()
    except (StoreUnavailable, ServiceError) as exc:
        return ServiceState(url=client.base_url, ok=False, status="unavailable", detail=str(exc))
    ok = ready.status == "ready"
    detail = ", ".join(f"{k}: {v}" for k, v in sorted(ready.checks.items()))
    return ServiceState(url=client.base_url, ok=ok, status="ready" if ok else "not ready", detail=detail)


async def _states(kg: AsyncKgApiClient, planner: AsyncPlannerClient) -> tuple[ServiceState, ServiceState]:
    kg_state, planner_state = await asyncio.gather(_state(kg), _state(planner))
    return kg_state, planner_state


@planning.get("/status", response_model=StatusResponse, summary="Whether kg_api and the planner answer")
async def status(kg: KgDep, planner: PlannerDep, settings: SettingsDep) -> StatusResponse:
    """Always 200: the page shows "knowledge service unavailable" while kg_api is not ready, and asks again
    every `poll_s` seconds until it is."""
    kg_state, planner_state = await _states(kg, planner)
    return StatusResponse(kg_api=kg_state, planner=planner_state, poll_s=settings.web_status_poll_s)


@ops.get("/healthz", response_model=Health, summary="The process is up")
async def healthz() -> Health:
    return Health(status="ok")


@ops.get("/readyz", response_model=Readiness, summary="Ready: kg_api and the planner answer ready",
         responses={503: {"model": Readiness}})
async def readyz(kg: KgDep, planner: PlannerDep) -> JSONResponse:
    kg_state, planner_state = await _states(kg, planner)
    checks = {"kg_api": "ok" if kg_state.ok else f"{kg_state.status}: {kg_state.detail}",
              "planner": "ok" if planner_state.ok else f"{planner_state.status}: {planner_state.detail}"}
    ok = kg_state.ok and planner_state.ok
    return JSONResponse(Readiness(status="ready" if ok else "unavailable", checks=checks).model_dump(),
                        status_code=200 if ok else 503)
