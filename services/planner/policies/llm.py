"""The llm policy: T_{i+1} = LLM(D, V, H, L), parsed and checked; an unusable answer is asked once
more (with the reason), and a second unusable answer, or an unreachable endpoint, falls back to the
best graph candidate (the kg policy's choice), flagged `fallback`."""

from __future__ import annotations

from collections.abc import Collection, Sequence

from kg_schema.graph import Dataset
from services.planner.policies.base import Decision, PlanContext
from services.planner.policies.kg import KgPolicy
from services.planner.policies.llm_client import ChatClient, LlmUnavailable
from services.planner.policies.parse import Parsed, Unusable, parse_alfred, parse_vln
from services.planner.policies.prompt import build_messages
from services.planner.schemas import Candidate

ATTEMPTS = 2


class LlmPolicy:
    name = "llm"

    def __init__(self, chat: ChatClient, fallback: KgPolicy,
                 vocabulary: Collection[str] | None = None) -> None:
        self.chat = chat
        self.fallback = fallback
        self.vocabulary = vocabulary

    async def decide(self, ctx: PlanContext, candidates: Sequence[Candidate]) -> Decision:
        feedback: str | None = None
        for _ in range(ATTEMPTS):
            try:
                answer = await self.chat.chat(build_messages(ctx, candidates, feedback))
            except LlmUnavailable as exc:
                return self._fall_back(ctx, candidates, str(exc))
            try:
                parsed = self._parse(ctx, answer)
            except Unusable as exc:
                feedback = str(exc)
                continue
            if parsed.step is None and not ctx.history:
                feedback = "the task has just started; it cannot be done already"
                continue
            if parsed.step is not None and any(parsed.step.same_as(f) for f in ctx.failures):
                feedback = "that subtask already failed at this step; propose a different one"
                continue
            return Decision(parsed.step)
        return self._fall_back(ctx, candidates, f"unusable answer twice: {feedback}")

    def _parse(self, ctx: PlanContext, answer: str) -> Parsed:
        if ctx.dataset is Dataset.ALFRED:
            return parse_alfred(answer, self.vocabulary)
        return parse_vln(answer)

    def _fall_back(self, ctx: PlanContext, candidates: Sequence[Candidate], reason: str) -> Decision:
        decision = self.fallback.choose(ctx, candidates)
        return Decision(decision.step, fallback=True, fallback_reason=reason, grounding=decision.grounding)
