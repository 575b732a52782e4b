"""`eventkg bench load` against the live planner (itself on a live kg_api over the real graph): the
plan/next mix read from its OpenAPI document, every request answered."""

from __future__ import annotations

import pytest

from bench.load import LoadOptions, run_load
from services.planner.alfred.plan_model import AlfredPlanModel
from tests.conftest import DATA_DIR
from tests.integration.planner.planner_harness import serve_planner

pytestmark = pytest.mark.integration


def test_bench_load_against_the_live_planner(kg_url: str, plan_model: AlfredPlanModel) -> None:
    with serve_planner(kg_url, plan_model) as url:
        result = run_load(LoadOptions(url=url, clients=(3,), seconds=60.0, max_requests=12, warmup=2,
                                      data_dir=DATA_DIR))
    assert result["mix"] == "plan" and result["endpoint"] == "POST /v1/plan/next"
    assert result["requests"] == 12 and result["errors"] == 0 and result["codes"] == {"200": 12}
    assert result["latency_ms"]["n"] == 12
