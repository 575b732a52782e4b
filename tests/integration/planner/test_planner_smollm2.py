"""The planner's llm policy through a REAL local LLM: SmolLM2-135M served by llama-cpp-python over HTTP.

The model is tiny, so these tests check that the path works end to end (prompt sent, answer parsed or
explicitly rejected, fallback flagged), not that it plans well; its quality is reported in
docs/evaluation.md as measured.
"""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest

from services.local_llm import MODEL_ALIAS, LocalLLMServer
from services.neo4j_local.server import free_port
from services.planner.alfred.plan_model import AlfredPlanModel
from tests.integration.planner.planner_harness import serve_planner

pytestmark = pytest.mark.integration
TASK = "Put a washed apple in the fridge."


@pytest.fixture(scope="module")
def llm_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    log = tmp_path_factory.mktemp("llm") / "llama_server.log"
    server = LocalLLMServer(port=free_port(), log=log).start(timeout=180)
    try:
        yield server.base_url
    finally:
        server.stop()


def test_the_local_llm_answers_openai_style(llm_url: str) -> None:
    r = httpx.post(f"{llm_url}/chat/completions", timeout=120, json={
        "model": MODEL_ALIAS, "max_tokens": 16,
        "messages": [{"role": "user", "content": "Say the word apple."}]})
    assert r.status_code == 200, r.text
    assert r.json()["choices"][0]["message"]["content"].strip()


@pytest.mark.parametrize("mode", ["planS", "planD"])
def test_plan_next_with_the_llm_policy_over_http(kg_url: str, plan_model: AlfredPlanModel, llm_url: str,
                                                 mode: str) -> None:
    with serve_planner(kg_url, plan_model, llm_base_url=llm_url, llm_model=MODEL_ALIAS, llm_timeout=120) as url:
        r = httpx.post(f"{url}/v1/plan/next", timeout=300,
                       json={"task": TASK, "mode": mode, "policy": "llm", "dataset": "alfred", "history": []})
    assert r.status_code == 200, r.text
    answer = r.json()
    assert answer["policy"] == "llm" and answer["mode"] == mode
    assert answer["done"] or answer["subtask"]["text"]
    if answer["fallback"]:
        # The model answered (it was reachable) but its answer was rejected twice: flagged, not hidden.
        assert (answer["fallback_reason"] or "").startswith("unusable answer twice"), answer["fallback_reason"]
    if mode == "planD":
        assert answer["candidates"] == []
