"""`build_server(kg_url, planner_url, api_key)`: an MCP server whose tools call kg_api and the planner.

Tools answer compact JSON (what an LLM reads: texts, counts, scores, uids to follow up with);
an error of a service (bad input, unknown uid, unavailable) is a tool error whose message says
what to change, not a crash of the server."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import Annotated, Any, Literal

from mcp.server.mcpserver import Context, MCPServer
from mcp.server.mcpserver.exceptions import ToolError
from pydantic import BaseModel, Field

from kg_schema.modes import PlanMode
from services.kg_api.client import AsyncKgApiClient, KgApiError, RetryPolicy
from services.kg_api.schemas import EndsNear, EventRef, Transition
from services.planner.client import AsyncPlannerClient
from services.web.http_client import ServiceError

DatasetName = Literal["alfred", "r2r", "reverie"]
ModeName = Literal["fused", "separate"]

INSTRUCTIONS = """Tools over VLN-EventKG, an event knowledge graph of fine subtasks mined from the
ALFRED, R2R and REVERIE benchmarks (NEXT = which subtask followed which, with counts). Use
similar_subtasks with the subtask just done to see what usually comes next, similar_tasks at the start of a
task, get_event / get_task / concept_next to follow uids and concepts, graph_stats for the graph's
size, and plan_next_subtask for the planner's choice of the next subtask."""


class SubtaskIn(BaseModel):
    """A subtask as plan_next_subtask returns it; pass it back as is (ALFRED's action and args
    identify the subgoal, so a re-plan can avoid exactly the failed one)."""

    text: str = Field(description="the subtask in words")
    action: str | None = Field(None, description="ALFRED subgoal action, e.g. PickupObject")
    args: list[str] | None = Field(None, description="ALFRED subgoal arguments, e.g. ['apple']")


def _subtask(s: SubtaskIn | str) -> dict[str, Any]:
    return {"text": s} if isinstance(s, str) else s.model_dump(exclude_none=True)


@dataclass
class Services:
    kg: AsyncKgApiClient
    planner: AsyncPlannerClient


def _services(ctx: Context) -> Services:
    services = ctx.request_context.lifespan_context
    assert isinstance(services, Services)  # what the lifespan below yields
    return services


def _service_error(service: str, exc: ServiceError) -> ToolError:
    """`<service>: HTTP <status>: <message> (<field>: <msg>; ...)`, so the model sees what to change."""
    status = f"HTTP {exc.status}: " if exc.status else ""
    fields = _fields(exc.body.get("error", {}).get("fields") if isinstance(exc.body, dict) else None)
    return ToolError(f"{service}: {status}{exc}{fields}")


def _kg_error(exc: KgApiError) -> ToolError:
    return _service_error("knowledge service", exc)


def _fields(fields: Any) -> str:
    """422's fields as `loc: msg; ...`, so the model sees what to change."""
    if not isinstance(fields, list) or not fields:
        return ""
    return " (" + "; ".join(f"{'.'.join(map(str, f.get('loc', [])))}: {f.get('msg')}" for f in fields
                            if isinstance(f, dict)) + ")"


def _event(e: EventRef) -> dict[str, Any]:
    out: dict[str, Any] = {"uid": e.uid, "text": e.text, "dataset": e.dataset.value}
    if e.action is not None:
        out["subgoal"] = f"{e.action}({', '.join(e.args or [])})"
    return out


def _transition(t: Transition) -> dict[str, Any]:
    return {**_event(t.event), "count": t.count, "probability": round(t.probability, 4)}


def _ends(e: EndsNear | None) -> dict[str, Any] | None:
    if e is None:
        return None
    return {"concept": e.concept, "steps_known": e.known, "source": e.source,
            "mean_actions": None if e.duration_mean is None else round(e.duration_mean, 2),
            "objects": [{"name": o.name, "count": o.count, "share": round(o.share, 4)} for o in e.objects]}


def build_server(kg_url: str, planner_url: str, api_key: str | None = None, timeout_s: float = 30.0) -> MCPServer:
    @asynccontextmanager
    async def lifespan(_: MCPServer) -> AsyncIterator[Services]:
        kg = AsyncKgApiClient(kg_url, api_key=api_key, timeout=timeout_s,
                              retry=RetryPolicy(retries=2, backoff_s=0.25, max_backoff_s=2.0,
                                                overload_wait_s=0.0))
        planner = AsyncPlannerClient(planner_url, timeout=timeout_s,
                                     retry=RetryPolicy(retries=2, backoff_s=0.25, max_backoff_s=2.0,
                                                       overload_wait_s=0.0))
        try:
            yield Services(kg, planner)
        finally:
            await kg.aclose()
            await planner.aclose()

    mcp = MCPServer("vln-eventkg", instructions=INSTRUCTIONS, lifespan=lifespan)

    @mcp.tool()
    async def similar_subtasks(
        ctx: Context,
        text: Annotated[str, Field(description="the subtask just done, e.g. 'pick up the apple'")],
        k: Annotated[int, Field(ge=1, le=50, description="how many similar subtasks")] = 5,
        mode: Annotated[ModeName, Field(description="fused: all datasets; separate: one dataset's")] = "fused",
        dataset: Annotated[DatasetName | None, Field(description="required with mode=separate")] = None,
        successors: Annotated[int, Field(ge=0, le=100, description="successors per subtask, by count")] = 5,
        ends: Annotated[bool, Field(description="also what each subtask's concept ends near")] = False,
    ) -> dict[str, Any]:
        """The k subtasks in the graph most similar to `text`, each with the subtasks that followed it
        (NEXT count and probability): what an agent usually does next. With `ends`, each also says
        where its concept's steps end (object classes, by count) and how many actions they take."""
        try:
            r = await _services(ctx).kg.retrieve(text, k=k, mode=mode, dataset=dataset, successors=successors,
                                                 ends=ends)
        except KgApiError as exc:
            raise _kg_error(exc) from exc
        return {"hits": [{**_event(h.event), "score": round(h.score, 4),
                          "successors": [_transition(s) for s in h.successors],
                          **({"ends": _ends(h.ends)} if ends else {})} for h in r.hits]}

    @mcp.tool()
    async def similar_tasks(
        ctx: Context,
        task: Annotated[str, Field(description="the coarse instruction, e.g. 'put a clean apple in the fridge'")],
        k: Annotated[int, Field(ge=1, le=50)] = 5,
        mode: Annotated[ModeName, Field(description="fused: all datasets; separate: one dataset's")] = "fused",
        dataset: Annotated[DatasetName | None, Field(description="required with mode=separate")] = None,
    ) -> dict[str, Any]:
        """At the start of a task: the k most similar coarse tasks in the graph and the first subtask of each."""
        try:
            r = await _services(ctx).kg.retrieve_start(task, k=k, mode=mode, dataset=dataset)
        except KgApiError as exc:
            raise _kg_error(exc) from exc
        return {"hits": [{"uid": h.task.uid, "text": h.task.text, "dataset": h.task.dataset.value,
                          "score": round(h.score, 4), "n_steps": h.task.n_steps,
                          "first_subtask": _event(h.first.event) | {"text": h.first.text} if h.first else None}
                         for h in r.hits]}

    @mcp.tool()
    async def get_event(
        ctx: Context,
        uid: Annotated[str, Field(description="an event uid from another tool, e.g. 'alfred:e:3f1c0a9d2b7e4c51'")],
        limit: Annotated[int, Field(ge=1, le=100, description="most successors / predecessors each")] = 10,
    ) -> dict[str, Any]:
        """One subtask (event) with the subtasks that followed it and preceded it, by count."""
        try:
            r = await _services(ctx).kg.event(uid, limit=limit)
        except KgApiError as exc:
            raise _kg_error(exc) from exc
        return {**_event(r.event), "concept": r.event.concept, "frequency": r.event.frequency,
                "successors": [_transition(s) for s in r.successors],
                "predecessors": [_transition(s) for s in r.predecessors]}

    @mcp.tool()
    async def get_task(
        ctx: Context, uid: Annotated[str, Field(description="a task uid from similar_tasks")],
    ) -> dict[str, Any]:
        """One coarse task with its ordered subtasks."""
        try:
            r = await _services(ctx).kg.task(uid)
        except KgApiError as exc:
            raise _kg_error(exc) from exc
        return {"uid": r.task.uid, "text": r.task.text, "dataset": r.task.dataset.value, "split": r.task.split,
                "task_type": r.task.task_type, "scan": r.task.scan,
                "steps": [{"i": s.i, "text": s.text, "event_uid": s.event.uid} for s in r.steps]}

    @mcp.tool()
    async def concept_next(
        ctx: Context,
        key: Annotated[str, Field(description="a concept key, e.g. 'PickupObject apple' or 'go kitchen'")],
        dataset: DatasetName,
        limit: Annotated[int, Field(ge=1, le=100)] = 10,
    ) -> dict[str, Any]:
        """The conceptualised successor distribution: which concepts follow `key`, with probabilities."""
        try:
            r = await _services(ctx).kg.concept_next(key, dataset, limit=limit)
        except KgApiError as exc:
            raise _kg_error(exc) from exc
        return {"key": r.concept.key, "dataset": r.concept.dataset.value, "out_count": r.out_count,
                "successors": [{"key": s.concept.key, "count": s.count, "probability": round(s.probability, 4)}
                               for s in r.successors]}

    @mcp.tool()
    async def concept_ends(
        ctx: Context,
        key: Annotated[str, Field(description="a concept key, e.g. 'GotoLocation countertop' or 'go kitchen'")],
        dataset: DatasetName,
    ) -> dict[str, Any]:
        """What a concept looks like when it is done: the object classes where its steps end (count and
        share of the steps whose end is known) and how many actions its steps take."""
        try:
            r = await _services(ctx).kg.concept_ends(key, dataset)
        except KgApiError as exc:
            raise _kg_error(exc) from exc
        return {"key": r.concept.key, "dataset": r.concept.dataset.value, **(_ends(r.ends) or {})}

    @mcp.tool()
    async def graph_stats(ctx: Context) -> dict[str, Any]:
        """Node counts per label, relationship counts, the embedding model, and per dataset the tasks,
        events and D_avg (mean primitive actions per subtask)."""
        try:
            r = await _services(ctx).kg.stats()
        except KgApiError as exc:
            raise _kg_error(exc) from exc
        return r.model_dump(mode="json")

    @mcp.tool()
    async def plan_next_subtask(
        ctx: Context,
        task: Annotated[str, Field(description="the coarse instruction")],
        history: Annotated[list[SubtaskIn | str], Field(
            description="the subtasks done so far, in order (as returned by this tool, or plain texts)")] = [],  # noqa: B006
        mode: Annotated[PlanMode, Field(description="planD: no graph; planS: the dataset's graph; planF: all")
                        ] = PlanMode.PLAN_F,
        dataset: DatasetName = "alfred",
        k: Annotated[int, Field(ge=1, le=50)] = 5,
        failed_subtask: Annotated[SubtaskIn | str | None, Field(
            description="a subtask that just failed: the planner proposes another one instead")] = None,
    ) -> dict[str, Any]:
        """The planner's next subtask for the task after `history` (done=true when the task is complete),
        with the graph candidates it chose from; with failed_subtask, a re-plan of that step."""
        body: dict[str, Any] = {"task": task, "history": [_subtask(h) for h in history], "mode": mode.value,
                                "dataset": dataset, "k": k}
        planner = _services(ctx).planner
        try:
            if failed_subtask is None:
                answer = await planner.next(body)
            else:
                answer = await planner.replan(body | {"failed_subtask": _subtask(failed_subtask),
                                                      "reason": "reported failing by the agent"})
        except ServiceError as exc:
            raise _service_error("planner", exc) from exc
        data = answer.model_dump(mode="json")
        return {"subtask": data.get("subtask"), "done": data.get("done"), "policy": data.get("policy"),
                "candidates": [{"text": c["text"], "count": c["count"], "score": round(c["score"], 4),
                                "dataset": c["dataset"]} for c in data.get("candidates", [])]}

    return mcp
