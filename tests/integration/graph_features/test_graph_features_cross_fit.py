"""Graph features over the real services: two train-fit fold graphs (the session's Neo4j and a scratch
one, each built by the real ingest and served by the real kg_api), the cross-fitting that reads a
step's features from the other fold's graph, a training run that asks both over HTTP, and `eval nav`
running the checkpoint in planS on dev-unseen (and refusing base mode)."""

from __future__ import annotations

import secrets
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import neo4j
import pytest

from evaluation.nav import NavEvalOptions, run_nav_evaluation
from evaluation.nav_priors import train_priors
from kg_schema.errors import BadInput
from kg_schema.graph import Dataset
from kg_schema.paths import PROJECT_ROOT
from kg_schema.settings import EmbeddingConfig
from kg_schema.splits import DEV_UNSEEN, TRAIN_FIT, TRAIN_FIT_FOLDS, fold_of
from services.agent.end_knowledge import CrossFitEnds, GraphEndKnowledge
from services.agent.environments.mp3d_graph import NavEpisode
from services.agent.nav_model.checkpoint import load_checkpoint
from services.agent.nav_model.training import TrainConfig, train
from services.agent.nav_split import read_episodes
from services.agent.settings import AgentSettings
from services.ingest.pipeline import ingest
from services.neo4j_local.server import LocalNeo4j, free_port
from tests.conftest import DATA_DIR, Neo4jServer, reset_graph
from tests.integration.planner.planner_harness import serve_kg_api, serve_planner

pytestmark = pytest.mark.integration

FOLD_LIMIT = 40  # R2R tasks per fold graph
A, B = TRAIN_FIT_FOLDS


@dataclass
class FoldGraphs:
    urls: dict[str, str]


def _build(driver: neo4j.Driver, database: str, fold: str) -> None:
    reset_graph(driver, database)
    ingest(driver, database, DATA_DIR, [Dataset.R2R], fold, EmbeddingConfig(_env_file=None),  # type: ignore[call-arg]
           limit=FOLD_LIMIT, progress=False)


@pytest.fixture(scope="module")
def folds(session_driver: neo4j.Driver, neo4j_server: Neo4jServer,
          tmp_path_factory: pytest.TempPathFactory) -> Iterator[FoldGraphs]:
    _build(session_driver, neo4j_server.database, A)
    scratch = LocalNeo4j(home=tmp_path_factory.mktemp("fold-b-neo4j"), lib_dir=PROJECT_ROOT / ".neo4j" / "lib",
                         bolt_port=free_port(), http_port=free_port(), heap="512m", pagecache="128m", browser=False)
    password = secrets.token_urlsafe(12)
    scratch.set_initial_password(password)
    scratch.start(timeout=180)
    other = Neo4jServer(scratch.bolt_uri, "neo4j", password)
    try:
        with neo4j.GraphDatabase.driver(other.uri, auth=(other.user, other.password)) as driver:
            _build(driver, "neo4j", B)
        with serve_kg_api(neo4j_server) as url_a, serve_kg_api(other) as url_b:
            yield FoldGraphs({A: url_a, B: url_b})
    finally:
        scratch.stop()


def _episode_of(fold: str) -> NavEpisode:
    episodes, _ = read_episodes(DATA_DIR, "r2r", TRAIN_FIT)
    return next(e for e in episodes if fold_of(e.scan) == fold)


def test_a_step_reads_the_expected_ends_of_the_graph_that_does_not_hold_its_house(folds: FoldGraphs) -> None:
    ends = CrossFitEnds(folds.urls, k=5)
    try:
        for fold, other in ((A, B), (B, A)):
            ep = _episode_of(fold)
            text = "walk into the bedroom and stop next to the bed"
            direct = GraphEndKnowledge(folds.urls[other], "r2r", fused=False)
            try:
                ends.prefetch([(ep, text), (ep, "go to the kitchen")])   # in one batch, as training asks
                assert ends(ep, text) == pytest.approx(direct(text))
                assert ends(ep, "go to the kitchen") == pytest.approx(direct("go to the kitchen"))
            finally:
                direct.close()
        assert any(ends(_episode_of(A), t) for t in ("walk into the kitchen", "go to the bathroom", "stop at the sink"))
    finally:
        ends.close()


def test_a_graph_holding_the_fold_it_serves_is_refused(folds: FoldGraphs) -> None:
    with pytest.raises(BadInput, match=f"serves the steps of {A} but holds r2r {A}"):
        CrossFitEnds({A: folds.urls[A], B: folds.urls[A]})


def test_a_model_trained_on_the_fold_graphs_runs_in_plans_on_dev_unseen_over_http(
        folds: FoldGraphs, tmp_path: Path) -> None:
    out = tmp_path / "graph.pt"
    card = train(TrainConfig(data_dir=DATA_DIR, out=out, datasets=("r2r",), split=TRAIN_FIT, epochs=1,
                             dagger_rounds=0, max_episodes=40, seed=0, progress=False, graph_features=folds.urls,
                             priors={"r2r": train_priors(DATA_DIR, "r2r", TRAIN_FIT).as_dict()}))
    assert card["graph_features"]["cross_fit"] == folds.urls and load_checkpoint(out).graph_features
    # The fold-a graph is part of train-fit: the leak guard lets it serve a dev-unseen evaluation.
    with serve_planner(folds.urls[A], None) as planner_url:
        def nav(mode: str) -> dict:
            return run_nav_evaluation(NavEvalOptions(
                data_dir=DATA_DIR, dataset="r2r", split=DEV_UNSEEN, mode=mode, backtrack=True, limit=3,
                model=str(out), kg_url=folds.urls[A], planner_url=planner_url, train_split=TRAIN_FIT,
                progress=False, baselines=False), AgentSettings(_env_file=None))  # type: ignore[call-arg]

        result = nav("planS")
        assert result["episodes"] == 3 and result["errors"] == 0
        with pytest.raises(BadInput, match="trained with --graph-features"):
            nav("base")
