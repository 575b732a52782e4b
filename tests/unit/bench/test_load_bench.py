"""`eventkg bench load`'s report over real HTTP against a small stand-in app (the kg_api and planner
runs are in tests/integration): its keys, codes counted by status, levels in order, the mix read from
the service's OpenAPI document, and texts that go on across levels instead of repeating."""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

import httpx
import pytest
from fastapi import FastAPI
from fastapi.responses import JSONResponse, PlainTextResponse

from bench.harness import serve_app_in_thread
from bench.load import FILLERS, LoadOptions, _pause, detect_mix, embedding_sources, format_table, novel_texts, run_load
from kg_schema.graph import Dataset
from kg_schema.paths import PROJECT_ROOT
from tests.conftest import DATA_DIR

LEVEL_KEYS = {"clients", "seconds", "requests", "errors", "qps", "latency_ms", "error_latency_ms", "codes",
              "load_average"}


def _stand_in(path: str) -> tuple[FastAPI, list[Any]]:
    """Answers `path`; every third request 503 (as an overloaded service would)."""
    app = FastAPI()
    seen: list[Any] = []

    @app.post(path)
    async def answer(body: dict[str, Any]) -> JSONResponse:
        seen.append(body)
        if len(seen) % 3 == 0:
            return JSONResponse({"error": {"code": "overloaded", "message": "busy"}}, status_code=503,
                                headers={"Retry-After": "1"})
        return JSONResponse({"hits": []})

    return app, seen


def _opts(url: str, **kw: Any) -> LoadOptions:
    base: dict[str, Any] = {"url": url, "clients": (2,), "seconds": 60.0, "max_requests": 30, "warmup": 3,
                            "data_dir": DATA_DIR, "datasets": (Dataset.ALFRED,), "seed": 1,
                            "honour_retry_after": False}
    return LoadOptions(**(base | kw))


def test_one_level_has_its_keys_at_the_top_and_counts_every_answer_by_status() -> None:
    app, seen = _stand_in("/v1/retrieve")
    with serve_app_in_thread(app, what="the stand-in") as url:
        result = run_load(_opts(url))
    assert result["endpoint"] == "POST /v1/retrieve" and result["mix"] == "retrieve" and result["seed"] == 1
    assert set(result) >= LEVEL_KEYS and len(result["levels"]) == 1
    assert result["requests"] == 30 and result["codes"] == {"200": 20, "503": 10} and result["errors"] == 10
    assert set(result["latency_ms"]) >= {"p50", "p99", "max"} and result["latency_ms"]["n"] == 20
    assert result["qps"] > 0 and len(result["load_average"]["before"]) == 3
    # retrieve bodies: fused k=5 with a held-out text behind a filler
    body = seen[-1]
    assert body["mode"] == "fused" and body["k"] == 5 and body["text"].startswith(FILLERS)
    json.dumps(result)
    assert "| python | 2 | 30 | 10 |" in format_table(result)


def test_levels_run_in_order_and_go_on_through_the_texts() -> None:
    app, seen = _stand_in("/v1/retrieve")
    with serve_app_in_thread(app, what="the stand-in") as url:
        result = run_load(_opts(url, clients=(1, 3), max_requests=12, warmup=0))
    assert [level["clients"] for level in result["levels"]] == [1, 3]
    assert "requests" not in result  # several levels: the figures are per level
    texts = [b["text"] for b in seen]
    assert len(texts) == 24 and len(set(texts)) == 24  # the second level did not start again from the first text


def test_the_mix_is_read_from_the_services_openapi_document() -> None:
    planner, seen = _stand_in("/v1/plan/next")
    with serve_app_in_thread(planner, what="the stand-in") as url:
        assert detect_mix(url) == "plan"
        result = run_load(_opts(url, max_requests=6, warmup=0))
    assert result["endpoint"] == "POST /v1/plan/next"
    assert seen[0]["dataset"] == "alfred" and seen[0]["policy"] == "kg" and "history" in seen[0]
    other = FastAPI()
    with serve_app_in_thread(other, what="not a service") as url, pytest.raises(ValueError, match="neither"):
        detect_mix(url)


def test_a_client_told_to_back_off_waits_its_retry_after() -> None:
    def answer(status: int, headers: dict[str, str]) -> httpx.Response:
        return httpx.Response(status, headers=headers)

    assert _pause(answer(503, {"Retry-After": "2"})) == 2.0 and _pause(answer(429, {"Retry-After": "0.5"})) == 0.5
    assert _pause(answer(200, {"Retry-After": "2"})) == 0.0 and _pause(answer(503, {})) == 0.0
    assert _pause(answer(503, {"Retry-After": "Wed, 21 Oct 2015 07:28:00 GMT"})) == 0.0  # a date: not followed


def test_each_level_reports_the_cpu_of_the_generator_and_of_each_watched_process() -> None:
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    try:
        app, _ = _stand_in("/v1/retrieve")
        with serve_app_in_thread(app, what="the stand-in") as url:
            result = run_load(_opts(url, seconds=1.0, max_requests=10_000_000, watch_pids=(busy.pid, gone.pid)))
    finally:
        busy.kill()
        busy.wait()
    cpu, per_answer = result["cpu_s"], result["cpu_ms_per_answer"]
    assert set(cpu) == set(per_answer) == {"load_generator", str(busy.pid)}  # the exited one is left out
    assert cpu[str(busy.pid)] > 0 and cpu["load_generator"] > 0  # a loop spinning for the whole level
    assert per_answer[str(busy.pid)] == pytest.approx(cpu[str(busy.pid)] * 1000 / result["codes"]["200"], rel=0.05)
    assert f"| python | 2 | {busy.pid} |" in format_table(result)


def test_cpu_used_is_the_difference_per_process_and_per_answer() -> None:
    from bench.load import cpu_used

    used = cpu_used({"load_generator": 1.0, "7": 2.0, "8": None}, {"load_generator": 1.5, "7": 4.0, "8": 3.0}, 100)
    assert used == {"cpu_s": {"load_generator": 0.5, "7": 2.0}, "cpu_ms_per_answer": {"load_generator": 5.0, "7": 20.0}}
    assert cpu_used({"load_generator": 1.0}, {"load_generator": 1.0}, 0)["cpu_ms_per_answer"] == {}


def test_novel_texts_are_distinct_and_carry_a_filler() -> None:
    texts = novel_texts({Dataset.ALFRED: ["pick up the apple", "go left"]}, seed=3)
    assert len(texts) == 2 * len(FILLERS) == len(set(texts))
    assert all(t.startswith(FILLERS) for t in texts)


def test_the_cli_names_a_bad_argument() -> None:
    out = subprocess.run([sys.executable, "-m", "cli", "bench", "load", "--url", "http://127.0.0.1:9", "--clients",
                          "0"], cwd=PROJECT_ROOT, capture_output=True, text=True)
    assert out.returncode == 2 and "--clients" in out.stderr and "Traceback" not in out.stderr


def test_the_go_peer_runs_each_level_again_on_the_next_texts_and_is_summarised_alike() -> None:
    app, seen = _stand_in("/v1/retrieve")
    with serve_app_in_thread(app, what="the stand-in") as url:
        result = run_load(_opts(url, clients=(1, 3), max_requests=12, warmup=0, peer="go",
                                honour_retry_after=True, seconds=30.0))
    assert result["peer"] == "go" and [level["clients"] for level in result["peer_levels"]] == [1, 3]
    texts = [b["text"] for b in seen]
    assert len(texts) == 48 and len(set(texts)) == 48  # python 1, go 1, python 3, go 3: never a text again
    for level in result["peer_levels"]:
        assert set(level) >= LEVEL_KEYS and level["requests"] == 12
        assert sum(level["codes"].values()) == 12 and level["errors"] == level["codes"].get("503", 0)
        assert level["latency_ms"]["n"] == level["codes"]["200"] and level["cpu_s"]["load_generator"] >= 0
    # a 503 with Retry-After 1 held its Go client back for a second: the level lasted at least that long
    assert max(level["seconds"] for level in result["peer_levels"]) >= 1.0
    table = format_table(result)
    assert "| python | 1 | 12 |" in table and "| go | 3 | 12 |" in table


def test_the_go_peer_names_a_bad_bodies_file(tmp_path: Any) -> None:
    from bench import load_go
    from kg_schema.errors import ConfigError

    bad = tmp_path / "bodies.jsonl"
    bad.write_text('{"text": "a"}\nnot json\n')
    with pytest.raises(ConfigError, match="line 2: not a JSON document"):
        load_go.run_level(load_go.loadgen_binary(), "http://127.0.0.1:9", "/v1/retrieve", bad, clients=1,
                          seconds=1.0, offset=0, max_requests=1, timeout_s=1.0, api_key=None,
                          honour_retry_after=True)


def test_each_level_counts_kg_apis_query_texts_by_source_from_its_metrics() -> None:
    app, seen = _stand_in("/v1/retrieve")

    @app.get("/metrics")
    async def metrics() -> PlainTextResponse:  # what kg_api's counter looks like there, one cache hit in four
        cached = len(seen) // 4
        return PlainTextResponse(f'# TYPE kg_api_embedding_texts_total counter\n'
                                 f'kg_api_embedding_texts_total{{source="model"}} {float(len(seen) - cached)}\n'
                                 f'kg_api_embedding_texts_total{{source="cache"}} {float(cached)}\n')

    with serve_app_in_thread(app, what="the stand-in") as url:
        assert embedding_sources(url) == {"model": 0.0, "cache": 0.0}
        result = run_load(_opts(url, clients=(1, 2), max_requests=16, warmup=4))
    first, second = (level["embedding_texts"] for level in result["levels"])
    assert first == {"cache": 4, "model": 12} and second == {"cache": 4, "model": 12}
    assert "| python | 2 | cache: 4, model: 12 |" in format_table(result)
    planner, _ = _stand_in("/v1/plan/next")  # no such counter: no such key
    with serve_app_in_thread(planner, what="the stand-in") as url:
        assert embedding_sources(url) is None
        assert "embedding_texts" not in run_load(_opts(url, max_requests=4, warmup=0))
