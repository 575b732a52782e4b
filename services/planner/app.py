"""The planner FastAPI app: `create_app(settings)`; the lifespan owns the kg_api and LLM clients."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI

from services.kg_api.client import AsyncKgApiClient, RetryPolicy
from services.planner import routes
from services.planner.alfred.plan_model import AlfredPlanModel
from services.planner.alfred.source import load_plan_model
from services.planner.core import PlannerCore
from services.planner.errors import install_planner_error_handlers
from services.planner.knowledge import Knowledge
from services.planner.policies.base import Policy
from services.planner.policies.kg import KgPolicy
from services.planner.policies.llm import LlmPolicy
from services.planner.policies.llm_client import ChatClient
from services.planner.settings import PlannerSettings, PolicyName, get_settings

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
                                              max_backoff_s=1.0))


def chat_client(settings: PlannerSettings) -> ChatClient:
    key = settings.llm_api_key.get_secret_value() if settings.llm_api_key else None
    return ChatClient(settings.llm_base_url, settings.llm_model, api_key=key, timeout=settings.llm_timeout,
                      retries=settings.llm_retries, max_tokens=settings.llm_max_tokens)


def build_policies(settings: PlannerSettings, plan_model: AlfredPlanModel | None,
                   chat: ChatClient) -> dict[PolicyName, Policy]:
    kg = KgPolicy(plan_model, max_steps=settings.max_plan_steps)
    vocabulary = plan_model.vocabulary.names if plan_model is not None else None
    return {PolicyName.KG: kg, PolicyName.LLM: LlmPolicy(chat, kg, vocabulary)}


async def _plan_model(app: FastAPI, settings: PlannerSettings) -> AlfredPlanModel | None:
    if not settings.plan_model:
        app.state.plan_model_status = "disabled (EVENTKG_PLAN_MODEL=false)"
        return None
    try:
        model = await asyncio.to_thread(load_plan_model, settings.alfred_data_dir, settings.plan_model_split)
    except Exception as exc:  # a missing data folder must not stop the service: kg works from L alone
        log.warning("no ALFRED plan model (%s): the kg policy uses the retrieved successors only", exc)
        app.state.plan_model_status = f"unavailable: {exc}"
        return None
    app.state.plan_model_status = f"ok ({model.examples} {settings.plan_model_split} plans)"
    return model


@asynccontextmanager
async def lifespan(app: FastAPI) -> AsyncIterator[None]:
    settings: PlannerSettings = app.state.settings
    client, chat = kg_client(settings), chat_client(settings)
    try:
        model: AlfredPlanModel | None = app.state.plan_model_override
        if model is None:
            model = await _plan_model(app, settings)
        else:
            app.state.plan_model_status = f"ok ({model.examples} plans, given)"
        app.state.core = PlannerCore(Knowledge(client), build_policies(settings, model, chat),
                                     settings.default_policy)
        yield
    finally:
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
    app.state.plan_model_status = "not loaded"
    install_planner_error_handlers(app, settings.kg_api_url, settings.retry_after_s)
    app.include_router(routes.ops)
    app.include_router(routes.router)
    return app
