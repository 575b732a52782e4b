"""The planner FastAPI app: `create_app(settings)`; the lifespan owns the kg_api and LLM clients and the
ALFRED plan model, built from the graph over kg_api and rebuilt when the graph's latest load changes."""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI

from services.kg_api.client import AsyncKgApiClient, RetryPolicy
from services.planner import routes
from services.planner.alfred.plan_model import AlfredPlanModel
from services.planner.alfred.source import LoadedModel, current_load, load_plan_model
from services.planner.core import PlannerCore
from services.planner.errors import install_planner_error_handlers
from services.planner.knowledge import Knowledge
from services.planner.policies.kg_config import KgPolicyConfig
from services.planner.policies.llm_client import ChatClient
from services.planner.settings import PlannerSettings, get_settings
from services.planner.wiring import build_core, build_policies
from services.web.admission import install_admission

log = logging.getLogger("services.planner")
API_VERSION = "1.0.0"
DESCRIPTION = """The EventNav planner: the next subtask of a coarse task, one at a time (paper eq. 4),
with L retrieved from the VLN-EventKG knowledge service over HTTP. Policies: `kg` (no LLM: the
graph's successors, task-conditioned) and `llm` (any OpenAI-compatible chat endpoint). Errors have the
body `{"error": {"code", "message", "fields"?}}`."""


def kg_client(settings: PlannerSettings) -> AsyncKgApiClient:
    key = settings.kg_api_key.get_secret_value() if settings.kg_api_key else None
    return AsyncKgApiClient(settings.kg_api_url, api_key=key, timeout=settings.kg_api_timeout,
                            retry=RetryPolicy(retries=settings.kg_api_retries, backoff_s=0.1,
                                              max_backoff_s=1.0, overload_wait_s=0.0))


def chat_client(settings: PlannerSettings) -> ChatClient:
    key = settings.llm_api_key.get_secret_value() if settings.llm_api_key else None
    return ChatClient(settings.llm_base_url, settings.llm_model, api_key=key, timeout=settings.llm_timeout,
                      retries=settings.llm_retries, max_tokens=settings.llm_max_tokens)


class PlanKnowledge:
    """The plan model the policies use and where it came from; `refresh` rebuilds it from the graph."""

    def __init__(self, settings: PlannerSettings, client: AsyncKgApiClient, chat: ChatClient) -> None:
        self.settings, self.client, self.chat = settings, client, chat
        self.config = KgPolicyConfig.from_file(settings.kg_policy_config)
        self.loaded: LoadedModel | None = None
        self.status = "not loaded"
        self.core: PlannerCore | None = None

    def use(self, model: AlfredPlanModel | None) -> None:
        policies = build_policies(model, self.config, self.settings.max_plan_steps, self.chat)
        if self.core is None:
            self.core = build_core(Knowledge(self.client), policies, self.config, self.settings.default_policy)
        else:
            self.core.policies = policies  # one assignment: a request sees the old or the new model

    async def load(self) -> None:
        """Build the model from the graph; on failure keep the one in use (kg then works from L alone)."""
        try:
            loaded = await load_plan_model(self.client, self.settings.plan_model_split)
        except Exception as exc:  # kg_api down or an empty graph must not stop the service
            log.warning("no ALFRED plan model from kg_api (%s): the kg policy uses the retrieved successors only",
                        exc)
            if self.loaded is None:
                self.status = f"unavailable: {exc}"
            return
        self.loaded = loaded
        self.status = f"ok ({loaded.describe()})"
        self.use(loaded.model)

    async def refresh(self) -> bool:
        """Rebuild when the graph's latest load is not the one the model was built from (or there is
        no model yet); True when it rebuilt."""
        try:
            load = await current_load(self.client, self.settings.plan_model_split)
        except Exception as exc:
            log.info("knowledge refresh: kg_api did not answer (%s)", exc)
            return False
        if self.loaded is not None and load == self.loaded.load:
            return False
        await self.load()
        return True

    async def keep_fresh(self) -> None:
        while True:
            await asyncio.sleep(self.settings.knowledge_refresh_s)
            await self.refresh()

    @property
    def load_uid(self) -> str:
        if self.loaded is None:
            return "none"
        return self.loaded.load.uid if self.loaded.load is not None else "no Load record"


@asynccontextmanager
async def lifespan(app: FastAPI) -> AsyncIterator[None]:
    settings: PlannerSettings = app.state.settings
    client, chat = kg_client(settings), chat_client(settings)
    knowledge = PlanKnowledge(settings, client, chat)
    refresher: asyncio.Task[None] | None = None
    try:
        given: AlfredPlanModel | None = app.state.plan_model_override
        if given is not None:
            knowledge.status = f"ok ({given.examples} plans, given)"
            knowledge.use(given)
        elif settings.plan_model:
            knowledge.use(None)
            await knowledge.load()
            if settings.knowledge_refresh_s > 0:
                refresher = asyncio.create_task(knowledge.keep_fresh())
        else:
            knowledge.status = "disabled (EVENTKG_PLAN_MODEL=false)"
            knowledge.use(None)
        app.state.knowledge = knowledge
        app.state.core = knowledge.core
        yield
    finally:
        if refresher is not None:
            refresher.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await refresher
        app.state.core = None
        await client.aclose()
        await chat.aclose()


def create_app(settings: PlannerSettings | None = None, plan_model: AlfredPlanModel | None = None) -> FastAPI:
    """`plan_model` skips building one from the data folder (tests, or a model built once elsewhere)."""
    settings = settings or get_settings()
    app = FastAPI(title="EventNav planner", version=API_VERSION, description=DESCRIPTION, lifespan=lifespan)
    app.state.settings = settings
    app.state.plan_model_override = plan_model
    app.state.core = None
    app.state.knowledge = None
    install_planner_error_handlers(app, settings.kg_api_url, settings.retry_after_s)
    install_admission(app, settings)
    app.include_router(routes.ops)
    app.include_router(routes.router)
    return app
