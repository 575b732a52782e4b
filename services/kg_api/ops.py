"""Operational routes, outside /v1 and never behind the API key: liveness, readiness, metrics."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response
from fastapi.responses import JSONResponse

from services.kg_api.deps import RuntimeDep
from services.kg_api.stats import readiness
from services.web.health import Health, Readiness

router = APIRouter(tags=["operations"])


@router.get("/healthz", response_model=Health, summary="The process is up")
async def healthz() -> Health:
    return Health(status="ok")


@router.get("/readyz", response_model=Readiness, summary="Ready to answer retrievals",
            responses={503: {"model": Readiness, "description": "not ready; `checks` says why"}})
async def readyz(rt: RuntimeDep) -> Response:
    """Ready when Neo4j answers, every vector index exists and is ONLINE, and its dimension equals
    the embedding model's."""
    result = await readiness(rt.store, rt.dimension)
    if result.status == "ready":
        return JSONResponse(result.model_dump())
    return JSONResponse(result.model_dump(), status_code=503,
                        headers={"Retry-After": str(rt.settings.retry_after_s)})


@router.get("/metrics", summary="Prometheus metrics", response_class=Response,
            responses={200: {"content": {"text/plain": {}}, "description": "Prometheus text format"}})
async def metrics(request: Request) -> Response:
    m = request.app.state.metrics
    return Response(m.render(), media_type=m.content_type)
