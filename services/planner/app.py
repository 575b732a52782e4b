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
from services.planner.policies.base import Policy
from services.planner.policies.kg import KgPolicy
from services.planner.policies.llm import LlmPolicy
from services.planner.policies.llm_client import ChatClient
from services.planner.settings import PlannerSettings, PolicyName, get_settings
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


def build_policies(settings: PlannerSettings, plan_model: AlfredPlanModel | None,
                   chat: ChatClient) -> dict[PolicyName, Policy]:
    kg = KgPolicy(plan_model, max_steps=settings.max_plan_steps, graph_weight=settings.graph_weight,
                  chain_weight=settings.chain_weight, goal_k=settings.goal_k, scene_k=settings.scene_k,
                  scene_vote=settings.scene_vote, scene_share=settings.scene_share,
                  source_every_fetch=settings.source_every_fetch)
    vocabulary = plan_model.vocabulary.names if plan_model is not None else None
    return {PolicyName.KG: kg, PolicyName.LLM: LlmPolicy(chat, kg, vocabulary)}


class PlanKnowledge:
    """The plan model the policies use and where it came from; `refresh` rebuilds it from the graph."""

    def __init__(self, settings: PlannerSettings, client: AsyncKgApiClient, chat: ChatClient) -> None:
        self.settings, self.client, self.chat = settings, client, chat
        self.loaded: LoadedModel | None = None
        self.status = "not loaded"
        self.core: PlannerCore | None = None

    def use(self, model: AlfredPlanModel | None) -> None:
        policies = build_policies(self.settings, model, self.chat)
        if self.core is None:
            # Neither the chain vote nor the goal's neighbours: the similar tasks are not asked for at all.
            uses = self.settings.chain_weight > 0 or self.settings.goal_k > 0
            chain_k = self.settings.chain_k if uses else 0
            self.core = PlannerCore(Knowledge(self.client), policies, self.settings.default_policy, chain_k=chain_k)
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
