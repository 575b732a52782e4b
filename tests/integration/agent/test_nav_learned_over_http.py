"""The learned action model in the full loop: a tiny model trained here on R2R train (the default
text input, the learned vocabulary the checkpoint carries), loaded by `eval nav --model PATH`, with
the real Neo4j, kg_api and planner over HTTP (the fixtures of conftest.py), on real val_seen
episodes with backtracking, and the end-of-episode rewind."""

from __future__ import annotations

from pathlib import Path

import pytest

from evaluation.nav import NavEvalOptions, run_nav_evaluation
from services.agent.nav_model.training import TrainConfig, train
from services.agent.settings import AgentSettings
from tests.conftest import DATA_DIR

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("learned") / "tiny.pt"
    train(TrainConfig(data_dir=DATA_DIR, out=out, datasets=("r2r",), epochs=2, dagger_rounds=0, max_episodes=80,
                      seed=0, progress=False, priors={"r2r": {"d_avg": 1.39, "moves_per_clause": 1.39}}))
    return out


@pytest.mark.parametrize("mode", ["planS", "planF"])
def test_the_learned_model_runs_the_loop_over_http(nav_kg_url: str, nav_planner_url: str, tiny_checkpoint: Path,
                                                   mode: str) -> None:
    out = run_nav_evaluation(NavEvalOptions(
        data_dir=DATA_DIR, dataset="r2r", split="val_seen", mode=mode, backtrack=True, limit=4,
        model=str(tiny_checkpoint), kg_url=nav_kg_url, planner_url=nav_planner_url, progress=False,
        baselines=False), AgentSettings(_env_file=None))  # type: ignore[call-arg]
    assert out["episodes"] == 4 and out["errors"] == 0
    assert out["model"] == "learned" and out["model_source"] == str(tiny_checkpoint)
    assert out["d_avg_source"].startswith("kg_api")
    # Every episode asked the planner for its first subtask; every backtrack was re-planned over HTTP.
    assert out["planner_calls"] >= out["episodes"] + out["replans"]
    assert out["replans"] == out["backtracks"]
    assert 0.0 <= out["sr"] <= 1.0 and out["tl"] > 0  # it moved


def test_the_rewind_ends_unfinished_episodes_where_stop_was_likeliest_over_http(
        nav_kg_url: str, nav_planner_url: str, tiny_checkpoint: Path) -> None:
    def run(rewind: str) -> dict:
        return run_nav_evaluation(NavEvalOptions(
            data_dir=DATA_DIR, dataset="r2r", split="val_seen", mode="planF", backtrack=True, limit=6,
            model=str(tiny_checkpoint), kg_url=nav_kg_url, planner_url=nav_planner_url, progress=False,
            baselines=False, rewind=rewind, max_moves=3), AgentSettings(_env_file=None))  # type: ignore[call-arg]

    # 3 moves: most episodes end on the budget before the tiny model stops, where a rewind may act.
    off, on = run("off"), run("best-stop")
    assert (off["rewind"], off["rewinds"], off["rewind_moves"]) == ("off", 0, 0)
    assert on["rewind"] == "best-stop" and on["errors"] == 0
    # The rewind acts after the episode's last decision: the planner's work and the backtracks are the same.
    assert (on["backtracks"], on["replans"], on["stopped_by"]) == (off["backtracks"], off["replans"], off["stopped_by"])
    assert 0 < on["rewinds"] <= on["rewind_moves"]          # the seeded tiny model rewinds 2 of 6 here
    # Its walk is in TL, and only its walk: TL grows exactly when it moved.
    assert (on["tl"] > off["tl"] + 1e-9) == (on["rewind_moves"] > 0)
    assert on["planner_calls"] == off["planner_calls"]


def test_the_oracle_r_and_the_policy_readings_drive_backtracking_over_http(
        nav_kg_url: str, nav_planner_url: str, tiny_checkpoint: Path) -> None:
    def run(**kw: object) -> dict:
        return run_nav_evaluation(NavEvalOptions(
            data_dir=DATA_DIR, dataset="r2r", split="val_seen", mode="planF", backtrack=True, audit=True, limit=6,
            model=str(tiny_checkpoint), kg_url=nav_kg_url, planner_url=nav_planner_url, progress=False,
            baselines=False, **kw), AgentSettings(_env_file=None))  # type: ignore[arg-type, call-arg]

    oracle = run(oracle_r=True)
    assert oracle["errors"] == 0 and oracle["model"] == "learned+oracle-r" and oracle["oracle_r"] is True
    # The ORACLE R is 0.9 or 0.1, never falling by steps: it backtracks below x only, on a wrong
    # turn, and every backtrack is re-planned by the planner over HTTP.
    audit = oracle["backtrack_audit"]
    assert oracle["backtracks"] > 0 and set(audit["reasons"]) == {"r_below_threshold"}
    assert oracle["replans"] == oracle["backtracks"] and oracle["planner_calls"] >= 6 + oracle["replans"]
    # The paired run without backtracking is the model's own: the oracle changes R, not the moves.
    assert audit["paired"]["without_backtracking"] == run()["backtrack_audit"]["paired"]["without_backtracking"]
    for reading in ("policy", "back"):
        out = run(r_reading=reading)
        assert out["errors"] == 0 and out["r_reading"] == reading and out["replans"] == out["backtracks"]
