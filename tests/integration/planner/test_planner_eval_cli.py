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
    # what the figures measure: the oracle signal, strict SR beside the loose one, HLP's gold
    assert replay["signal"] == "oracle" and replay["signal_noise"] is None
    assert 0.0 <= replay["strict_sr"] <= replay["sr"] and "next gold subgoal" in replay["strict_sr_definition"]
    assert result["hlp_gold"].startswith("plan.high_pddl") and result["train_split"] == "train"
    assert 0 <= result["hlp_gold_differs"] <= result["episodes"]
    assert result["scene_k"] >= 0 and result["scene_vote"] >= 0


def test_eval_plan_scene_guess_flags_reach_the_json(capsys: pytest.CaptureFixture[str], kg_url: str) -> None:
    result = _eval(capsys, kg_url, "--policy", "kg", "--mode", "planS", "--set", "scene_k=3", "--set", "scene_vote=2")
    assert (result["scene_k"], result["scene_vote"]) == (3, 2.0)
    assert 0.0 <= result["hlp_accuracy"] <= result["interaction_accuracy"] <= 1.0


def test_eval_plan_with_signal_noise_labels_it(capsys: pytest.CaptureFixture[str], kg_url: str) -> None:
    result = _eval(capsys, kg_url, "--policy", "kg", "--mode", "planS", "--backtrack",
                   "--set", "signal_noise=[0.05,0.1]", "--set", "signal_seed=2")
    assert result["replay"]["signal"] == "noisy s_flip=0.05 r_std=0.1 seed=2"
    assert result["replay"]["signal_noise"] == {"s_flip": 0.05, "r_std": 0.1, "seed": 2}


@pytest.mark.parametrize(("split", "train_split", "message"), [
    # the graph of this package holds an ALFRED train load, which contains train-holdout
    ("train-holdout", "train-fit", "holds tasks of the evaluated split train-holdout: load alfred:train:"),
    ("train", "valid_seen", "holds tasks of the evaluated split train: load alfred:train:"),
    # refused before kg_api is asked
    ("valid_seen", "valid_seen", "--train-split valid_seen holds the tasks of the evaluated split valid_seen"),
    ("train-holdout", "train", "--train-split train holds the tasks of the evaluated split train-holdout"),
])
def test_eval_plan_refuses_a_leak(capsys: pytest.CaptureFixture[str], kg_url: str, split: str, train_split: str,
                                  message: str) -> None:
    code = main(["eval", "plan", "--alfred", str(DATA_DIR), "--split", split, "--train-split", train_split,
                 "--limit", "3", "--kg-url", kg_url, "--json", "--quiet"])
    assert code == 2
    assert message in capsys.readouterr().err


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
