"""One place that wires a planner: the policies over a plan model, and the core that asks the
knowledge service for L and the similar tasks. The service (services.planner.app), `eventkg eval
plan` and the tuning script all build theirs here, from a `KgPolicyConfig`."""

from __future__ import annotations

from services.planner.alfred.plan_model import AlfredPlanModel
from services.planner.core import PlannerCore
from services.planner.knowledge import Knowledge
from services.planner.policies.base import Policy
from services.planner.policies.kg import KgPolicy
from services.planner.policies.kg_config import KgPolicyConfig
from services.planner.policies.llm import LlmPolicy
from services.planner.policies.llm_client import ChatClient
from services.planner.settings import PolicyName


def build_policies(plan_model: AlfredPlanModel | None, config: KgPolicyConfig, max_steps: int,
                   chat: ChatClient | None) -> dict[PolicyName, Policy]:
    """The kg policy, and the LLM policy (which falls back to it) when there is a chat endpoint."""
    kg = KgPolicy(plan_model, max_steps=max_steps, config=config)
    policies: dict[PolicyName, Policy] = {PolicyName.KG: kg}
    if chat is not None:
        vocabulary = plan_model.vocabulary.names if plan_model is not None else None
        policies[PolicyName.LLM] = LlmPolicy(chat, kg, vocabulary)
    return policies


def build_core(knowledge: Knowledge, policies: dict[PolicyName, Policy], config: KgPolicyConfig,
               default_policy: PolicyName = PolicyName.KG) -> PlannerCore:
    """The core over kg_api (`knowledge`, its retrieval cache); it asks for similar tasks only when
    the configuration reads them."""
    return PlannerCore(knowledge, policies, default_policy, chain_k=config.similar_tasks, route_k=config.route_k)
