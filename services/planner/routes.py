"""The planner's routes: /v1/plan/next, /v1/plan/replan, and the operational /healthz, /readyz."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Request
from fastapi.responses import JSONResponse

from kg_schema.errors import StoreUnavailable
from services.planner.core import PlannerCore
from services.planner.schemas import PlanRequest, PlanResponse, ReplanRequest
from services.web.errors import ErrorResponse, ServiceStarting
from services.web.health import Health, Readiness

_ERRORS: dict[int | str, dict[str, Any]] = {
    422: {"model": ErrorResponse, "description": "invalid input; `error.fields` names each field"},
    502: {"model": ErrorResponse, "description": "the knowledge service answered with an error"},
    503: {"model": ErrorResponse, "description": "the knowledge service is unavailable, or the planner is still "
          "starting; retry after the Retry-After seconds"},
}


def get_core(request: Request) -> PlannerCore:
    core: PlannerCore | None = getattr(request.app.state, "core", None)
    if core is None:
        raise ServiceStarting("the planner is starting: retry shortly")
    return core


CoreDep = Annotated[PlannerCore, Depends(get_core)]
router = APIRouter(prefix="/v1/plan", tags=["planning"], responses=_ERRORS)
ops = APIRouter(tags=["operations"])


@router.post("/next", response_model=PlanResponse, summary="The next subtask (or done)")
async def plan_next(request: PlanRequest, core: CoreDep) -> PlanResponse:
    """T_{i+1} = policy(D, V, H, L): L is retrieved from the knowledge service with the last subtask
    (at the start, with the task), except in planD."""
    return await core.plan(request)


@router.post("/replan", response_model=PlanResponse, summary="A different subtask for a failed step")
async def plan_replan(request: ReplanRequest, core: CoreDep) -> PlanResponse:
    """After a backtrack: the same context as when `failed_subtask` was planned, plus the failure; the
    answer is never the failed subtask again."""
    return await core.plan(request)


@ops.get("/healthz", response_model=Health, summary="The process is up")
async def healthz() -> Health:
    return Health(status="ok")


@ops.get("/readyz", response_model=Readiness, summary="Ready: the knowledge service answers",
         responses={503: {"model": Readiness}})
async def readyz(request: Request) -> JSONResponse:
    checks: dict[str, str] = {}
    core: PlannerCore | None = getattr(request.app.state, "core", None)
    if core is None:
        checks["startup"] = "not finished"
    else:
        try:
            ready = await core.knowledge.client.ready()
            checks["kg_api"] = "ok" if ready.status == "ready" else f"not ready: {ready.checks}"
        except StoreUnavailable as exc:
            checks["kg_api"] = f"unreachable: {exc}"
    knowledge = getattr(request.app.state, "knowledge", None)
    checks["plan_model"] = knowledge.status if knowledge is not None else "not loaded"
    checks["knowledge_load"] = knowledge.load_uid if knowledge is not None else "none"
    # Whoever evaluates through the planner checks that graph's provenance (the leak guard).
    checks["kg_api_url"] = core.knowledge.client.base_url if core is not None else "unknown"
    ok = checks.get("kg_api") == "ok"
    return JSONResponse(Readiness(status="ready" if ok else "unavailable", checks=checks).model_dump(),
                        status_code=200 if ok else 503)
