"""dev-unseen end to end: `eval plan` and `eval nav` on the held-out environments against a
train-fit graph, plan model, checkpoint and priors over HTTP, and the leak guard refusing a graph (its
real Neo4j Load records), a checkpoint and priors that hold one of dev-unseen's environments."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import neo4j
import pytest

from cli.main import main
from evaluation.leak_guard import SplitLeak
from evaluation.nav import NavEvalOptions, run_nav_evaluation
from kg_schema.splits import DEV_UNSEEN, TRAIN_FIT, VLN_DEV_UNSEEN_SCANS
from services.agent.settings import AgentSettings
from tests.conftest import DATA_DIR, Neo4jServer
from tests.integration.dev_unseen.conftest import tiny_checkpoint

pytestmark = pytest.mark.integration


def _nav(kg_url: str, planner_url: str, model: Path, mode: str, **kw: object) -> dict:
    options: dict[str, object] = {"train_split": TRAIN_FIT, **kw}
    return run_nav_evaluation(NavEvalOptions(
        data_dir=DATA_DIR, dataset="r2r", split=DEV_UNSEEN, mode=mode, backtrack=True, limit=4, model=str(model),
        kg_url=kg_url, planner_url=planner_url, progress=False, baselines=False,
        **options), AgentSettings(_env_file=None))  # type: ignore[arg-type, call-arg]


def test_eval_plan_runs_on_dev_unseen_against_a_train_fit_graph(capsys: pytest.CaptureFixture[str],
                                                                fit_kg_url: str) -> None:
    for preset in ([], ["--preset", "retrieval-off"]):  # the similar-task retrieval on and off
        code = main(["eval", "plan", "--alfred", str(DATA_DIR), "--split", DEV_UNSEEN, "--train-split", TRAIN_FIT,
                     "--limit", "6", "--kg-url", fit_kg_url, "--policy", "kg", "--mode", "planS",
                     *preset, "--json", "--quiet"])
        assert code == 0
        result = json.loads(capsys.readouterr().out)
        assert result["split"] == DEV_UNSEEN and result["train_split"] == TRAIN_FIT and result["episodes"] == 6
        assert 0.0 <= result["hlp_accuracy"] <= 1.0


@pytest.mark.parametrize("mode", ["base", "planF"])
def test_eval_nav_runs_on_dev_unseen_over_http(fit_kg_url: str, fit_planner_url: str, fit_checkpoint: Path,
                                               mode: str) -> None:
    out = _nav(fit_kg_url, fit_planner_url, fit_checkpoint, mode)
    assert out["split"] == DEV_UNSEEN and out["episodes"] == 4 and out["errors"] == 0
    assert out["trained_on_episodes"] == 0 and out["d_avg_source"].startswith("kg_api")
    if mode == "planF":
        assert out["planner_calls"] >= out["episodes"]


def test_the_eval_nav_cli_names_the_split_and_runs(capsys: pytest.CaptureFixture[str], fit_kg_url: str,
                                                   fit_checkpoint: Path) -> None:
    code = main(["eval", "nav", "--data", str(DATA_DIR), "--dataset", "r2r", "--split", DEV_UNSEEN,
                 "--train-split", TRAIN_FIT, "--model", str(fit_checkpoint), "--kg-url", fit_kg_url,
                 "--limit", "3", "--set", "baselines=false", "--quiet", "--json"])
    assert code == 0
    assert json.loads(capsys.readouterr().out)["episodes"] == 3


def test_the_graphs_end_objects_weigh_the_agent_in_planf_over_http(fit_kg_url: str, fit_planner_url: str,
                                                                  fit_checkpoint: Path) -> None:
    out = _nav(fit_kg_url, fit_planner_url, fit_checkpoint, "planF", end_weight=0.3)
    assert out["episodes"] == 4 and out["errors"] == 0 and out["config"]["end_weight"] == 0.3
    assert out["sr_scan_interval"] is None or len(out["sr_scan_interval"]) == 2
    assert sum(s["episodes"] for s in out["sr_by_scan"].values()) == 4


def test_plan_diff_compares_plans_and_plans_of_the_same_run_do_not_differ(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], fit_kg_url: str, fit_planner_url: str,
        fit_checkpoint: Path) -> None:
    files = {}
    for mode in ("planS", "planF"):
        files[mode] = tmp_path / f"{mode}.json"
        out = run_nav_evaluation(NavEvalOptions(
            data_dir=DATA_DIR, dataset="r2r", split=DEV_UNSEEN, mode=mode, backtrack=True, limit=4,
            model=str(fit_checkpoint), kg_url=fit_kg_url, planner_url=fit_planner_url, progress=False,
            baselines=False, train_split=TRAIN_FIT), AgentSettings(_env_file=None),  # type: ignore[call-arg]
            episodes_file=files[mode])
        assert out["errors"] == 0
    assert main(["eval", "plan-diff", str(files["planS"]), str(files["planF"]), "--json"]) == 0
    diff = json.loads(capsys.readouterr().out)
    assert diff["episodes"] == 4
    assert diff["first_difference_at_replan"] + diff["first_difference_at_next"] == diff["plans_differ"]
    assert main(["eval", "plan-diff", str(files["planF"]), str(files["planF"]), "--json"]) == 0
    same = json.loads(capsys.readouterr().out)
    assert same["plans_differ"] == 0 and same["sr_a"] == same["sr_b"] == diff["sr_b"]


def test_eval_ends_scores_dev_unseen_steps_against_the_train_fit_graph(capsys: pytest.CaptureFixture[str],
                                                                       fit_kg_url: str) -> None:
    code = main(["eval", "ends", "--data", str(DATA_DIR), "--dataset", "reverie", "--split", DEV_UNSEEN,
                 "--kg-url", fit_kg_url, "--limit", "20", "--json"])
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert result["split"] == DEV_UNSEEN and result["steps"] > 20 and result["last_steps"] == 20
    assert all(0.0 <= v <= 1.0 for v in result["auc"].values())
    assert result["steps_with_known_concept"] > 0  # concepts of unseen houses' steps the small graph knows
    code = main(["eval", "ends", "--data", str(DATA_DIR), "--dataset", "reverie", "--split", TRAIN_FIT,
                 "--kg-url", fit_kg_url, "--limit", "5"])
    assert code != 0 and f"holds tasks of the evaluated split {TRAIN_FIT}" in capsys.readouterr().err


def test_a_checkpoint_trained_in_a_dev_unseen_house_is_refused(fit_kg_url: str, fit_planner_url: str,
                                                               tmp_path: Path) -> None:
    leaky = tiny_checkpoint(tmp_path / "unseen.pt", DEV_UNSEEN)
    with pytest.raises(SplitLeak, match=rf"split dev-unseen: checkpoint {leaky} was built from scan \w+"):
        _nav(fit_kg_url, fit_planner_url, leaky, "base")


def test_priors_measured_on_train_are_refused(fit_kg_url: str, fit_planner_url: str, fit_checkpoint: Path) -> None:
    with pytest.raises(SplitLeak, match="the priors of --train-split train was built from scan"):
        _nav(fit_kg_url, fit_planner_url, fit_checkpoint, "base", train_split="train")


@pytest.fixture
def loads_edited(session_driver: neo4j.Driver, neo4j_server: Neo4jServer) -> Iterator[neo4j.Driver]:
    """The graph's Load records, restored after a test has changed what they say."""
    records, _, _ = session_driver.execute_query("MATCH (l:Load) RETURN l.uid AS uid, l.environments AS envs",
                                                 database_=neo4j_server.database)
    yield session_driver
    for r in records:
        session_driver.execute_query("MATCH (l:Load {uid: $uid}) SET l.environments = $envs",
                                     uid=r["uid"], envs=r["envs"], database_=neo4j_server.database)


def test_a_graph_holding_a_dev_unseen_house_is_refused_by_eval_nav(
        loads_edited: neo4j.Driver, neo4j_server: Neo4jServer, fit_kg_url: str, fit_planner_url: str,
        fit_checkpoint: Path) -> None:
    house = sorted(VLN_DEV_UNSEEN_SCANS)[0]
    loads_edited.execute_query("MATCH (l:Load {dataset: 'reverie'}) SET l.environments = l.environments + $house",
                               house=[house], database_=neo4j_server.database)
    with pytest.raises(SplitLeak, match=rf"split dev-unseen: the graph at {fit_kg_url} \(load reverie:{TRAIN_FIT}:"
                                        rf"\S+\) was built from scan {house}, which dev-unseen holds out"):
        _nav(fit_kg_url, fit_planner_url, fit_checkpoint, "planF")


def test_a_graph_that_does_not_record_its_environments_is_refused_by_both_evaluations(
        capsys: pytest.CaptureFixture[str], loads_edited: neo4j.Driver, neo4j_server: Neo4jServer,
        fit_kg_url: str, fit_planner_url: str, fit_checkpoint: Path) -> None:
    # A load written before environments were recorded, as every train-fit graph built before was.
    loads_edited.execute_query("MATCH (l:Load) REMOVE l.environments", database_=neo4j_server.database)
    with pytest.raises(SplitLeak, match="does not record the scans it was built from"):
        _nav(fit_kg_url, fit_planner_url, fit_checkpoint, "planF")
    code = main(["eval", "plan", "--alfred", str(DATA_DIR), "--split", DEV_UNSEEN, "--train-split", TRAIN_FIT,
                 "--limit", "3", "--kg-url", fit_kg_url, "--json", "--quiet"])
    assert code == 2
    err = capsys.readouterr().err
    assert "split dev-unseen: the graph at" in err and "does not record the floor plans it was built from" in err


def test_the_results_page_is_regenerated_from_runs_on_a_small_graph(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, fit_kg_url: str, fit_checkpoint: Path) -> None:
    plan = ["eval", "plan", "--alfred", str(DATA_DIR), "--split", DEV_UNSEEN, "--train-split", TRAIN_FIT,
            "--limit", "4", "--kg-url", fit_kg_url, "--json", "--quiet"]
    nav = ["eval", "nav", "--data", str(DATA_DIR), "--dataset", "r2r", "--split", DEV_UNSEEN, "--train-split",
           TRAIN_FIT, "--model", str(fit_checkpoint), "--kg-url", fit_kg_url, "--limit", "3", "--json", "--quiet",
           "--set", "baselines=false"]
    runs = {"plan.json": plan, "nav.json": nav}
    for name, argv in runs.items():
        assert main(argv) == 0
        (tmp_path / name).write_text(capsys.readouterr().out)
    (tmp_path / "runs.toml").write_text(
        '[[run]]\nbenchmark = "ALFRED HLP"\nrow = "kg planS"\ncolumn = "dev-unseen"\nmetric = "hlp_accuracy"\n'
        f'file = "plan.json"\ncommand = "eventkg {" ".join(plan[:6])}"\n\n'
        '[[run]]\nbenchmark = "R2R SR"\nrow = "learned, base"\ncolumn = "dev-unseen"\nmetric = "sr"\n'
        f'file = "nav.json"\ncommand = "eventkg {" ".join(nav[:8])}"\n')
    out = tmp_path / "results.md"
    assert main(["report", "results", "--runs", str(tmp_path / "runs.toml"), "--out", str(out)]) == 0
    page = out.read_text()
    hlp = json.loads((tmp_path / "plan.json").read_text())["hlp_accuracy"]
    sr = json.loads((tmp_path / "nav.json").read_text())["sr"]
    assert "ALFRED HLP" in page and "R2R SR" in page
    assert f"{100 * hlp:.1f}" in page and f"{100 * sr:.1f}" in page
    assert main(["report", "results", "--runs", str(tmp_path / "runs.toml"), "--out", str(out), "--check"]) == 0
