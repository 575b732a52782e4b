"""The agent's planner: the planner service over HTTP (POST /v1/plan/next, /v1/plan/replan) through
its Python client (services.planner.client), as the agent's `Planner` protocol (services.agent.plan).

The agent never imports the planner's code, only its client and wire schemas: the request bodies
are the planner's JSON contract (docs/planner.md, the planner's OpenAPI). The planner, in turn, asks
kg_api for L over HTTP.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from kg_schema.errors import BadInput, StoreUnavailable
from kg_schema.modes import PlanMode, values
from services.agent.plan import PlanStep
from services.planner.client import PlannerClient, PlannerError
from services.planner.schemas import PlanResponse

PLAN_MODES = values(PlanMode)


def _subtask(step: PlanStep) -> dict[str, Any]:
    body: dict[str, Any] = {"text": step.text}
    if step.action:
        body["action"] = step.action
        body["args"] = list(step.args or ())
    return body


class HttpPlanner:
    """One planner service, one dataset, one mode and policy; keeps the failed subtasks of the step
    being re-planned so that none is proposed again (`earlier_failures`)."""

    def __init__(self, base_url: str, dataset: str, mode: str, policy: str | None = "kg", k: int = 5,
                 timeout: float = 30.0, client: PlannerClient | None = None) -> None:
        if mode not in PLAN_MODES:
            raise BadInput(f"planner mode must be one of {', '.join(PLAN_MODES)}, got {mode!r}")
        self.base_url = base_url.rstrip("/")
        self.dataset, self.mode, self.policy, self.k = dataset, mode, policy, k
        self._client = client or PlannerClient(self.base_url, timeout=timeout)
        self._owns_client = client is None
        self._failures: list[PlanStep] = []
        self._failures_at: int | None = None
        self.calls = 0
        self.fallbacks = 0
        self.last_candidates: list[dict[str, Any]] = []

    def close(self) -> None:
        if self._owns_client:
            self._client.close()

    def __enter__(self) -> HttpPlanner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def ready(self) -> dict[str, Any]:
        """GET /readyz; StoreUnavailable when the planner (or its kg_api) does not answer ready."""
        try:
            ready = self._client.ready()
        except PlannerError as exc:
            raise StoreUnavailable(f"planner at {self.base_url} unreachable: {exc}") from exc
        if ready.status != "ready":
            raise StoreUnavailable(f"planner at {self.base_url} is not ready: {ready.model_dump()}")
        return ready.model_dump()

    def _body(self, task: str, caption: str | None, history: Sequence[PlanStep],
              last_subtask: PlanStep | None) -> dict[str, Any]:
        body: dict[str, Any] = {"task": task, "history": [_subtask(s) for s in history], "mode": self.mode,
                                "dataset": self.dataset, "k": self.k}
        if caption:
            body["caption"] = caption
        if last_subtask is not None:
            body["last_subtask"] = _subtask(last_subtask)
        if self.policy:
            body["policy"] = self.policy
        return body

    def _step(self, answer: PlanResponse) -> PlanStep:
        self.calls += 1
        self.last_candidates = [c.model_dump() for c in answer.candidates]
        self.fallbacks += int(bool(answer.fallback))
        sub = answer.subtask
        if answer.done or sub is None:
            return PlanStep(text="", done=True)
        return PlanStep(text=sub.text, action=sub.action, args=tuple(sub.args) if sub.args is not None else None)

    def next(self, task: str, caption: str | None, history: Sequence[PlanStep],
             last_subtask: PlanStep | None) -> PlanStep:
        self._failures, self._failures_at = [], None
        return self._step(self._client.next(self._body(task, caption, history, last_subtask)))

    def replan(self, task: str, caption: str | None, history: Sequence[PlanStep],
               last_subtask: PlanStep | None, failed_subtask: PlanStep, reason: str) -> PlanStep:
        if self._failures_at != len(history):
            self._failures, self._failures_at = [], len(history)
        body = self._body(task, caption, history, last_subtask)
        body["failed_subtask"] = _subtask(failed_subtask)
        body["reason"] = reason or "backtrack"
        body["earlier_failures"] = [_subtask(s) for s in self._failures]
        step = self._step(self._client.replan(body))
        self._failures.append(failed_subtask)
        return step


class WholeInstructionPlanner:
    """Base mode, no planner: the whole instruction is the one subtask. A re-plan gives it again (the
    agent, back at the start, then avoids the first move that failed)."""

    def next(self, task: str, caption: str | None, history: Sequence[PlanStep],
             last_subtask: PlanStep | None) -> PlanStep:
        return PlanStep(text="", done=True) if history else PlanStep(text=task)

    def replan(self, task: str, caption: str | None, history: Sequence[PlanStep],
               last_subtask: PlanStep | None, failed_subtask: PlanStep, reason: str) -> PlanStep:
        return PlanStep(text=task)
