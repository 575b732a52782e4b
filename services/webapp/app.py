"""The web app: `create_app(settings)`. The lifespan owns the kg_api and planner clients (HTTP only:
the app has no Neo4j access) and the workspace of the datasets' folder; the page is static files,
built from TypeScript by scripts/setup.sh (services/webapp/frontend), served from /."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.responses import FileResponse, HTMLResponse
from fastapi.staticfiles import StaticFiles

from kg_schema.paths import PROJECT_ROOT
from services.kg_api.client import AsyncKgApiClient
from services.planner.client import AsyncPlannerClient
from services.web.http_client import RetryPolicy
from services.webapp import routes
from services.webapp.errors import install_web_error_handlers
from services.webapp.settings import WebSettings, get_settings
from services.webapp.workspace import Workspace

API_VERSION = "1.0.0"
DESCRIPTION = """The VLN-EventKG web page's API: the graph's answers (kg_api over HTTP), a goal's plan step by
step (the planner over HTTP), and the episodes, trajectories and plans files of `eventkg eval`, with the
scans' navigation graphs by floor. Errors have the body `{"error": {"code", "message", "fields"?}}`;
503 `kg_api_unavailable` is the page's "knowledge service unavailable"."""
FRONTEND = PROJECT_ROOT / "services" / "webapp" / "frontend"
# The page waits on these calls: fail over to the "unavailable" state fast rather than retry for long.
FAST = RetryPolicy(retries=1, backoff_s=0.1, max_backoff_s=0.5, overload_wait_s=0.0)

NOT_BUILT = """<!doctype html><title>VLN-EventKG</title><p>The page is not built: run <code>bash scripts/setup.sh
</code> (it builds services/webapp/frontend with npm).</p>"""


def kg_client(settings: WebSettings) -> AsyncKgApiClient:
    key = settings.kg_api_key.get_secret_value() if settings.kg_api_key else None
    return AsyncKgApiClient(settings.kg_api_url, api_key=key, timeout=settings.web_service_timeout, retry=FAST)


def planner_client(settings: WebSettings) -> AsyncPlannerClient:
    return AsyncPlannerClient(settings.planner_url, timeout=settings.web_service_timeout, retry=FAST)


@asynccontextmanager
async def lifespan(app: FastAPI) -> AsyncIterator[None]:
    settings: WebSettings = app.state.settings
    app.state.kg, app.state.planner = kg_client(settings), planner_client(settings)
    app.state.workspace = Workspace(settings.datasets_dir)
    try:
        yield
    finally:
        await app.state.kg.aclose()
        await app.state.planner.aclose()


def _page(app: FastAPI) -> None:
    built = (FRONTEND / "dist" / "main.js").is_file()

    @app.get("/", include_in_schema=False, response_model=None)
    async def index() -> FileResponse | HTMLResponse:
        if not built:
            return HTMLResponse(NOT_BUILT, status_code=503)
        return FileResponse(FRONTEND / "public" / "index.html", headers={"Cache-Control": "no-cache"})

    if built:
        app.mount("/static/js", StaticFiles(directory=FRONTEND / "dist"), name="js")
    app.mount("/static", StaticFiles(directory=FRONTEND / "public"), name="static")


def create_app(settings: WebSettings | None = None) -> FastAPI:
    settings = settings or get_settings()
    app = FastAPI(title="VLN-EventKG web", version=API_VERSION, description=DESCRIPTION, lifespan=lifespan)
    app.state.settings = settings
    install_web_error_handlers(app, settings.retry_after_s)
    app.include_router(routes.ops)
    app.include_router(routes.graph)
    app.include_router(routes.planning)
    app.include_router(routes.episodes)
    _page(app)
    return app
