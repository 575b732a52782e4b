"""`eventkg bench planner`: latency of POST /v1/plan/next (kg policy, its kg_api call included).

Requests replay real ALFRED goals step by step (expert history prefixes, so both the start retrieval
and the subtask retrieval paths are measured). The planner is started in-process under uvicorn on a
free local port unless --planner-url names a running one; kg_api must be running. Bounded: at most
--requests timed requests after --warmup untimed ones, within --max-seconds, all to 127.0.0.1 unless
told otherwise.
"""

from __future__ import annotations

import asyncio
import contextlib
import statistics
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

from bench.harness import percentile, serve_app_in_thread
from kg_schema.graph import Dataset
from services.agent.environments.alfred_replay import gold_subgoals
from services.ingest.readers import read_dataset
from services.kg_api.client import AsyncKgApiClient


@dataclass(frozen=True)
class BenchOptions:
    kg_url: str
    alfred_dir: Path
    split: str = "valid_seen"
    requests: int = 500
    warmup: int = 50
    concurrency: int = 1
    mode: str = "planS"
    planner_url: str | None = None
    max_seconds: float = 300.0  # wall-clock budget of the timed requests: the loop always stops


def plan_bodies(data_dir: Path, split: str, mode: str = "planS", limit: int | None = None) -> list[dict[str, Any]]:
    """/v1/plan/next bodies: each ALFRED goal of `split` at every step of its expert history."""
    records, _ = read_dataset(Dataset.ALFRED, data_dir, split)
    bodies: list[dict[str, Any]] = []
    for record in records:
        gold = [{"text": s.text, "action": s.action, "args": list(s.args or ())} for s in gold_subgoals(record)]
        for i in range(len(gold)):
            bodies.append({"task": record.text, "history": gold[:i], "mode": mode, "dataset": "alfred",
                           "k": 5, "policy": "kg"})
            if limit is not None and len(bodies) >= limit:
                return bodies
    return bodies


def request_bodies(opts: BenchOptions) -> list[dict[str, Any]]:
    return plan_bodies(opts.alfred_dir, opts.split, opts.mode, limit=opts.requests + opts.warmup)


@contextlib.contextmanager
def local_planner(kg_url: str) -> Iterator[str]:
    from services.planner.app import create_app
    from services.planner.settings import get_settings

    app = create_app(get_settings().model_copy(update={"kg_api_url": kg_url}))
    with serve_app_in_thread(app, timeout_s=120, what="the planner") as url:
        yield url


async def _measure(url: str, bodies: list[dict[str, Any]], opts: BenchOptions) -> dict[str, Any]:
    client_ms: list[float] = []
    server_ms: list[float] = []
    errors = 0
    gate = asyncio.Semaphore(opts.concurrency)
    async with httpx.AsyncClient(base_url=url, timeout=30) as client:
        for body in bodies[:opts.warmup]:
            await client.post("/v1/plan/next", json=body)

        deadline = time.monotonic() + opts.max_seconds

        async def one(body: dict[str, Any]) -> None:
            nonlocal errors
            async with gate:
                if time.monotonic() > deadline:
                    return
                t0 = time.perf_counter()
                r = await client.post("/v1/plan/next", json=body)
                elapsed = (time.perf_counter() - t0) * 1000
                if r.status_code != 200:
                    errors += 1
                    return
                client_ms.append(elapsed)
                server_ms.append(r.json()["latency_ms"])

        started = time.perf_counter()
        await asyncio.gather(*(one(b) for b in bodies[opts.warmup:]))
        wall = time.perf_counter() - started
    kg_ms = await _kg_api_alone(opts.kg_url, bodies[opts.warmup:])
    if not client_ms:
        raise RuntimeError(f"no successful request ({errors} errors)")
    return {
        "endpoint": "POST /v1/plan/next", "policy": "kg", "mode": opts.mode, "requests": len(client_ms),
        "errors": errors, "concurrency": opts.concurrency, "split": opts.split,
        "p50_ms": round(percentile(client_ms, 50), 2), "p90_ms": round(percentile(client_ms, 90), 2),
        "p99_ms": round(percentile(client_ms, 99), 2), "mean_ms": round(statistics.fmean(client_ms), 2),
        "max_ms": round(max(client_ms), 2), "server_p50_ms": round(percentile(server_ms, 50), 2),
        "server_p99_ms": round(percentile(server_ms, 99), 2), "throughput_rps": round(len(client_ms) / wall, 1),
        # The same retrievals sent to kg_api directly: the part of the latency that is the graph's.
        "kg_api_p50_ms": round(percentile(kg_ms, 50), 2), "kg_api_p99_ms": round(percentile(kg_ms, 99), 2),
    }


async def _kg_api_alone(kg_url: str, bodies: list[dict[str, Any]]) -> list[float]:
    from services.planner.core import query_of
    from services.planner.knowledge import Knowledge
    from services.planner.schemas import PlanRequest

    client = AsyncKgApiClient(kg_url, timeout=30)
    knowledge = Knowledge(client)
    out = []
    try:
        for body in bodies:
            query = query_of(PlanRequest.model_validate(body))
            t0 = time.perf_counter()
            await knowledge.candidates(query)
            out.append((time.perf_counter() - t0) * 1000)
    finally:
        await client.aclose()
    return out


def run_bench(opts: BenchOptions) -> dict[str, Any]:
    bodies = request_bodies(opts)
    if len(bodies) <= opts.warmup:
        raise RuntimeError(f"only {len(bodies)} requests could be built from {opts.split}")
    if opts.planner_url:
        return asyncio.run(_measure(opts.planner_url, bodies, opts))
    with local_planner(opts.kg_url) as url:
        return asyncio.run(_measure(url, bodies, opts))
