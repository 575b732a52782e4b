"""`eventkg eval plan` on a small slice of valid_seen against the live kg_api."""

from __future__ import annotations

import json

import pytest

from cli.main import main
from tests.conftest import DATA_DIR

pytestmark = pytest.mark.integration


def _eval(capsys: pytest.CaptureFixture[str], kg_url: str, *extra: str) -> dict:
    code = main(["eval", "plan", "--alfred", str(DATA_DIR), "--split", "valid_seen", "--limit", "6",
                 "--kg-url", kg_url, "--json", "--quiet", *extra])
    assert code == 0
    return json.loads(capsys.readouterr().out)


def test_eval_plan_kg_reports_every_metric(capsys: pytest.CaptureFixture[str], kg_url: str) -> None:
    result = _eval(capsys, kg_url, "--policy", "kg", "--mode", "planS", "--backtrack")
    assert result["episodes"] == 6 and result["split"] == "valid_seen" and result["backtrack"] is True
    for key in ("hlp_accuracy", "interaction_accuracy", "next_subtask_accuracy"):
        assert 0.0 <= result[key] <= 1.0
    assert result["interaction_accuracy"] >= result["hlp_accuracy"]
    replay = result["replay"]
    assert set(replay) >= {"sr", "gc", "plwsr", "plwgc"} and "not the AI2-THOR simulator" in replay["environment"][0]
    assert replay["plwsr"] <= replay["sr"] and replay["plwgc"] <= replay["gc"]


def test_eval_plan_nearest_goal_baseline(capsys: pytest.CaptureFixture[str], kg_url: str) -> None:
    result = _eval(capsys, kg_url, "--policy", "nearest-goal")
    assert result["policy"] == "nearest-goal" and result["episodes"] == 6 and result["next_subtask_accuracy"] >= 0


def test_bench_planner_measures_plan_next(capsys: pytest.CaptureFixture[str], kg_url: str) -> None:
    code = main(["bench", "planner", "--kg-url", kg_url, "--alfred", str(DATA_DIR), "--requests", "20",
                 "--warmup", "3", "--json"])
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert result["requests"] == 20 and result["errors"] == 0 and result["policy"] == "kg"
    assert 0 < result["p50_ms"] <= result["p99_ms"] <= result["max_ms"]
