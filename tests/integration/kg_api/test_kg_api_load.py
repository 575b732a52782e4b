"""kg_api under load over real HTTP on the real graph: `eventkg bench load` against the live service,
and the admission queue flooded (the overflow answered 503 `overloaded` with Retry-After at once,
everything admitted answered normally, the service fine afterwards). No timing assertions."""

from __future__ import annotations

import asyncio

import httpx
import pytest

from bench.load import LoadOptions, run_load
from kg_schema.graph import Dataset
from services.web.timing import parse_header
from tests.conftest import DATA_DIR
from tests.integration.kg_api.conftest import AppFactory
from tests.integration.kg_api.kg_api_harness import GraphTruth

pytestmark = pytest.mark.integration


def test_bench_load_against_the_live_service(kg_graph: GraphTruth, base_url: str) -> None:
    opts = LoadOptions(url=base_url, clients=(1, 4), seconds=60.0, max_requests=16, warmup=2, data_dir=DATA_DIR,
                       datasets=(Dataset.ALFRED, Dataset.R2R), peer="go")
    result = run_load(opts)
    assert result["mix"] == "retrieve" and result["endpoint"] == "POST /v1/retrieve"  # read from its OpenAPI
    assert [level["clients"] for level in result["peer_levels"]] == [1, 4]  # each level again, by the Go generator
    for level in result["levels"] + result["peer_levels"]:
        assert level["requests"] == 16 and level["errors"] == 0 and level["codes"] == {"200": 16}
        assert level["latency_ms"]["n"] == 16 and level["qps"] > 0
        # one query text per request, each counted by where its vector came from (kg_api's /metrics)
        assert sum(level["embedding_texts"].values()) == 16 and "model" in level["embedding_texts"]


async def _flood(url: str, n: int) -> tuple[list[httpx.Response], httpx.Response]:
    async with httpx.AsyncClient(base_url=url, timeout=60, limits=httpx.Limits(max_connections=n)) as client:
        # Connections first, so the requests themselves arrive together.
        await asyncio.gather(*(client.get("/healthz") for _ in range(n)))
        answers = await asyncio.gather(*(client.post("/v1/retrieve", json={"text": f"then pick up apple {i}", "k": 3})
                                         for i in range(n)))
        after = await client.post("/v1/retrieve", json={"text": "pick up the apple", "k": 3})
    return list(answers), after


def test_a_flood_beyond_the_admission_queue_gets_early_503s_and_the_rest_is_served(
        kg_graph: GraphTruth, start_app: AppFactory) -> None:
    with start_app(admission_limit=1, admission_queue=1, admission_max_wait_ms=60_000,
                   overload_retry_after_s=3) as url:
        answers, after = asyncio.run(_flood(url, 48))
        metrics = httpx.get(url + "/metrics").text
    codes = [r.status_code for r in answers]
    assert set(codes) == {200, 503} and codes.count(200) >= 2  # one served, one queued, at the least
    for r in answers:
        if r.status_code == 503:
            assert r.headers["Retry-After"] == "3" and r.json()["error"]["code"] == "overloaded"
        else:
            assert len(r.json()["hits"]) == 3
    assert f"kg_api_overloaded_total {float(codes.count(503))}" in metrics
    assert after.status_code == 200  # the places were given back


def test_server_timing_gives_each_stage_and_bench_load_sums_them(kg_graph: GraphTruth, start_app: AppFactory) -> None:
    with start_app(server_timing=True) as url:
        answer = httpx.post(url + "/v1/retrieve", json={"text": "then pick up the apple", "k": 3}, timeout=30)
        result = run_load(LoadOptions(url=url, clients=(1,), seconds=60.0, max_requests=8, warmup=1,
                                      data_dir=DATA_DIR, datasets=(Dataset.ALFRED,)))
    assert answer.status_code == 200 and len(answer.json()["hits"]) == 3
    stages = parse_header(answer.headers["Server-Timing"])
    for stage in ("app", "admission", "handler", "embed", "model", "graph", "bolt", "neo4j", "rows", "respond"):
        assert stage in stages and stages[stage] >= 0, stage
    # (bolt may also hold a stored-embedding lookup made inside embed, before the event texts are read)
    assert stages["app"] >= stages["handler"] >= max(stages["embed"], stages["graph"]) and stages["model"] > 0
    summary = result["levels"][0]["stages_ms"]
    assert summary["client"]["n"] == 8 and summary["graph"]["n"] == 8 and "outside_app" in summary


def test_without_the_setting_there_is_no_server_timing(kg_graph: GraphTruth, base_url: str) -> None:
    answer = httpx.post(base_url + "/v1/retrieve", json={"text": "then pick up the apple", "k": 3}, timeout=30)
    assert answer.status_code == 200 and "server-timing" not in answer.headers
