"""One planning step: retrieve L for the last subtask (or the task, at the start), let the policy
choose, and answer with timing. Used by the HTTP routes and, in-process, by the evaluation."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

from kg_schema.errors import BadInput
from kg_schema.graph import Dataset
from kg_schema.records import Subtask
from services.planner import schemas
from services.planner.knowledge import Knowledge, RetrievalQuery
from services.planner.policies.base import Decision, PlanContext, Policy
from services.planner.schemas import Candidate, PlanRequest, PlanResponse, ReplanRequest
from services.planner.settings import PolicyName


def from_wire(s: schemas.Subtask) -> Subtask:
    """A subtask of a request as the policies see it."""
    return Subtask(s.text, s.action, tuple(s.args) if s.args is not None else None)


def to_wire(s: Subtask) -> schemas.Subtask:
    return schemas.Subtask(text=s.text, action=s.action, args=list(s.args) if s.args is not None else None)


def context_of(request: PlanRequest) -> PlanContext:
    failed = from_wire(request.failed_subtask) if isinstance(request, ReplanRequest) else None
    reason = request.reason if isinstance(request, ReplanRequest) else None
    earlier = tuple(from_wire(s) for s in request.earlier_failures) if isinstance(request, ReplanRequest) else ()
    return PlanContext(task=request.task, caption=request.caption,
                       history=tuple(from_wire(s) for s in request.history), dataset=request.dataset,
                       mode=request.mode, scene=request.scene, failed=failed, reason=reason,
                       earlier_failures=earlier)


def query_of(request: PlanRequest) -> RetrievalQuery:
    last = request.query
    return RetrievalQuery(text=last.text if last else request.task, start=last is None, k=request.k,
                          mode=request.mode, dataset=request.dataset)


@dataclass
class PlannerCore:
    knowledge: Knowledge
    policies: dict[PolicyName, Policy]
    default_policy: PolicyName = PolicyName.KG
    chain_k: int = 0  # ALFRED: similar tasks whose chains are retrieved with L (0: none; KgPolicyConfig.similar_tasks)
    route_k: int = 0  # R2R/REVERIE: the same at an instruction's first piece (0: none; KgPolicyConfig.route_k)

    def similar_k(self, request: PlanRequest) -> int:
        """How many similar tasks this step reads: ALFRED on every step, navigation at its start only
        (the route expansion of the first piece; a re-plan retries without it)."""
        if request.dataset is Dataset.ALFRED:
            return self.chain_k
        starting = not request.history and not isinstance(request, ReplanRequest)
        return self.route_k if starting else 0

    def policy(self, name: PolicyName | None) -> Policy:
        chosen = name or self.default_policy
        policy = self.policies.get(chosen)
        if policy is None:
            raise BadInput(f"policy {chosen.value!r} is not configured here; available: "
                           f"{', '.join(p.value for p in self.policies)}")
        return policy

    async def plan(self, request: PlanRequest, policy: Policy | None = None) -> PlanResponse:
        """`policy` overrides the request's (the evaluation's baselines are policies too)."""
        started = time.perf_counter()
        policy = policy or self.policy(request.policy)
        ctx = context_of(request)
        k = self.similar_k(request)
        if k > 0:
            candidates, similar = await asyncio.gather(
                self.knowledge.candidates(query_of(request)),
                self.knowledge.similar(request.task, k, request.mode, request.dataset))
            ctx = replace(ctx, similar=similar)
        else:
            candidates = await self.knowledge.candidates(query_of(request))
        decision = await policy.decide(ctx, candidates)
        return respond(request, policy, candidates, decision, started)


def respond(request: PlanRequest, policy: Policy, candidates: Sequence[Candidate], decision: Decision,
            started: float) -> PlanResponse:
    return PlanResponse(
        subtask=to_wire(decision.step) if decision.step is not None else None, done=decision.done,
        candidates=list(candidates), policy=policy.name, mode=request.mode,
        fallback=decision.fallback, fallback_reason=decision.fallback_reason,
        latency_ms=round((time.perf_counter() - started) * 1000, 3), grounding=decision.grounding)
