"""`eventkg bench planner-startup`: seconds from starting `eventkg serve planner` to its /readyz
answering 200 with the ALFRED plan model built from the graph over kg_api, against a limit.

Each run is a fresh planner process (its imports, its kg_api reads, its model build), so the figure
is what an operator waits for. The machine's load average is recorded before and after each run:
on a shared machine it decides the figure as much as the code does.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from typing import Any

import httpx

from bench.harness import child_env, serve_subprocess
from services.neo4j_local.server import free_port


@dataclass(frozen=True)
class StartupOptions:
    kg_url: str
    runs: int = 3
    limit_s: float = 30.0          # the bound on start-up with the full train graph
    timeout_s: float = 300.0       # give up on a run (it is then reported as failed, not timed)


def _load_average() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def one_run(opts: StartupOptions) -> dict[str, Any]:
    port = free_port()
    env = child_env(EVENTKG_KG_API_URL=opts.kg_url, EVENTKG_KNOWLEDGE_REFRESH_S="0", EVENTKG_PLAN_MODEL="true")
    argv = [sys.executable, "-m", "cli", "serve", "planner", "--port", str(port), "--log-level", "warning"]
    before = _load_average()
    started = time.perf_counter()
    with serve_subprocess(argv, port, env=env, ready_path="/readyz", timeout_s=opts.timeout_s,
                          what="the planner") as url:
        seconds = time.perf_counter() - started
        checks = httpx.get(f"{url}/readyz", timeout=10).json()["checks"]
    return {"seconds": round(seconds, 2), "plan_model": checks.get("plan_model"),
            "knowledge_load": checks.get("knowledge_load"), "load_average_before": before,
            "load_average_after": _load_average()}


def run_startup_bench(opts: StartupOptions) -> dict[str, Any]:
    runs = [one_run(opts) for _ in range(opts.runs)]
    worst = max(r["seconds"] for r in runs)
    built = all(str(r["plan_model"]).startswith("ok (") for r in runs)
    return {"runs": runs, "limit_s": opts.limit_s, "worst_s": worst,
            "median_s": sorted(r["seconds"] for r in runs)[len(runs) // 2],
            "plan_model_built": built, "within_limit": built and worst <= opts.limit_s}
