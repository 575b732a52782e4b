"""`eventkg serve mcp` with the MCP SDK's own client: over stdio (the command as an MCP host
launches it) and over streamable HTTP, against the live kg_api and planner."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from typing import Any

import anyio
import httpx
import pytest
from mcp import Client
from mcp.client.stdio import StdioServerParameters

from kg_schema.paths import PROJECT_ROOT
from services.neo4j_local.server import free_port
from tests.integration.clients.clients_harness import Live

pytestmark = pytest.mark.integration
TOOLS = {"similar_subtasks", "similar_tasks", "get_event", "get_task", "concept_next", "concept_ends",
         "graph_stats", "plan_next_subtask"}


def _argv(live: Live, *extra: str) -> list[str]:
    return ["-m", "cli", "serve", "mcp", "--kg-url", live.kg_url, "--planner-url", live.planner_url, *extra]


def _data(result: Any) -> Any:
    assert not result.is_error, result.content
    return result.structured_content if result.structured_content is not None else json.loads(result.content[0].text)


def _error(result: Any) -> str:
    assert result.is_error, result
    return " ".join(c.text for c in result.content)


def test_stdio_tools_answer_from_the_live_services(live: Live) -> None:
    facts = json.loads(live.facts_file.read_text())
    params = StdioServerParameters(command=sys.executable, args=_argv(live), cwd=str(PROJECT_ROOT), env=live.env())

    async def session() -> None:
        async with Client(params, read_timeout_seconds=120) as client:
            listed = await client.list_tools()
            assert {t.name for t in listed.tools} == TOOLS
            assert all(t.description for t in listed.tools)

            hits = _data(await client.call_tool("similar_subtasks", {"text": facts["event"]["text"], "k": 3}))["hits"]
            assert hits[0]["uid"] == facts["event"]["uid"] and hits[0]["score"] > 0.99
            truth = {s["uid"]: s["count"] for s in facts["event"]["successors"]}
            assert hits[0]["successors"] and all(truth[s["uid"]] == s["count"] for s in hits[0]["successors"])

            start = _data(await client.call_tool("similar_tasks", {"task": facts["task"]["text"], "k": 3,
                                                                   "mode": "separate", "dataset": "alfred"}))
            mine = [h for h in start["hits"] if h["uid"] == facts["task"]["uid"]]
            assert mine and mine[0]["first_subtask"]["uid"] == facts["task"]["steps"][0]["event"]

            event = _data(await client.call_tool("get_event", {"uid": facts["event"]["uid"], "limit": 100}))
            assert {s["uid"]: s["count"] for s in event["successors"]} == truth

            task = _data(await client.call_tool("get_task", {"uid": facts["task"]["uid"]}))
            assert [s["event_uid"] for s in task["steps"]] == [s["event"] for s in facts["task"]["steps"]]

            concept = _data(await client.call_tool("concept_next", {"key": facts["concept"]["key"],
                                                                    "dataset": "alfred", "limit": 100}))
            assert concept["out_count"] == sum(s["count"] for s in facts["concept"]["successors"])

            ends = _data(await client.call_tool("concept_ends", {"key": facts["concept"]["key"],
                                                                 "dataset": "alfred"}))
            assert [(o["name"], o["count"]) for o in ends["objects"]] == [
                (o["name"], o["count"]) for o in facts["concept"]["ends"]]
            assert ends["steps_known"] > 0 and ends["source"]
            hits = _data(await client.call_tool("similar_subtasks", {"text": facts["event"]["text"], "k": 2,
                                                                      "ends": True}))
            assert all(h["ends"]["concept"] for h in hits["hits"])

            stats = _data(await client.call_tool("graph_stats", {}))
            assert all(stats["labels"][k] == v for k, v in facts["labels"].items())

            plan = _data(await client.call_tool("plan_next_subtask", {
                "task": "Put a heated apple in the fridge.", "mode": "planS", "dataset": "alfred"}))
            assert plan["done"] is False and plan["subtask"]["text"] and plan["candidates"]
            again = _data(await client.call_tool("plan_next_subtask", {
                "task": "Put a heated apple in the fridge.", "mode": "planS", "dataset": "alfred",
                "failed_subtask": plan["subtask"]}))
            assert again["subtask"] != plan["subtask"]
            second = _data(await client.call_tool("plan_next_subtask", {
                "task": "Put a heated apple in the fridge.", "mode": "planS", "dataset": "alfred",
                "history": [plan["subtask"]]}))
            assert second["done"] is False and second["subtask"] != plan["subtask"]

            # Errors are tool errors the model can read, and the server keeps serving.
            assert "no event" in _error(await client.call_tool("get_event", {"uid": "alfred:e:0000000000000000"}))
            assert "dataset is required" in _error(await client.call_tool(
                "similar_subtasks", {"text": "go to the kitchen", "mode": "separate"}))
            assert "k" in _error(await client.call_tool("similar_subtasks", {"text": "go", "k": 0}))
            assert "planner: HTTP 422" in _error(await client.call_tool(
                "plan_next_subtask", {"task": "Put a heated apple in the fridge.", "k": 50, "history": ["x"] * 101}))
            assert _data(await client.call_tool("graph_stats", {}))["labels"]

    anyio.run(session)


def test_stdio_without_the_api_key_says_so(live: Live) -> None:
    env = {k: v for k, v in live.env().items() if k != "EVENTKG_API_KEY"}
    params = StdioServerParameters(command=sys.executable, args=_argv(live), cwd=str(PROJECT_ROOT), env=env)

    async def session() -> None:
        async with Client(params, read_timeout_seconds=120) as client:
            message = _error(await client.call_tool("graph_stats", {}))
            assert "API key" in message and "401" in message

    anyio.run(session)


def test_streamable_http_transport(live: Live) -> None:
    port = free_port()
    proc = subprocess.Popen([sys.executable, *_argv(live, "--transport", "streamable-http", "--port", str(port))],
                            cwd=PROJECT_ROOT, env=live.env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                httpx.get(f"http://127.0.0.1:{port}/mcp", timeout=2)
                break
            except httpx.TransportError:
                assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read() if proc.stderr else ""
                time.sleep(0.2)

        async def session() -> None:
            async with Client(f"http://127.0.0.1:{port}/mcp") as client:
                assert {t.name for t in (await client.list_tools()).tools} == TOOLS
                stats = _data(await client.call_tool("graph_stats", {}))
                assert stats["model"]["dimension"] == 384

        anyio.run(session)
    finally:
        proc.terminate()
        proc.wait(timeout=30)
