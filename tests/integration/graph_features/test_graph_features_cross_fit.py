"""Graph features over the real services: `eventkg serve fold-graphs` building the two train-fit fold
graphs (real ingest, a scratch Neo4j each) and serving each by the real kg_api, the cross-fitting that
reads a step's features from the other fold's graph, a training run that asks both over HTTP, and
`eval nav` running the checkpoint in planS on dev-unseen (and refusing base mode)."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from bench.harness import serve_subprocess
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
from services.ingest.fold_graphs import build_fold, fold_graph
from services.neo4j_local.server import free_port
from tests.conftest import DATA_DIR
from tests.integration.planner.planner_harness import serve_planner

pytestmark = pytest.mark.integration

FOLD_LIMIT = 40  # R2R tasks per fold graph
A, B = TRAIN_FIT_FOLDS


@dataclass
class FoldGraphs:
    urls: dict[str, str]
    root: Path


def _ready(url: str, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            if httpx.get(url + "/readyz", timeout=2).status_code == 200:
                return
        except httpx.TransportError:
            pass
        assert time.monotonic() < deadline, f"{url} was not ready"
        time.sleep(0.25)


@pytest.fixture(scope="module")
def folds(tmp_path_factory: pytest.TempPathFactory) -> Iterator[FoldGraphs]:
    """`eventkg serve fold-graphs` as a researcher runs it: both folds built into scratch servers
    and served; stopped with SIGTERM (the servers with it), then reopened to show it builds once."""
    root = tmp_path_factory.mktemp("fold-graphs")
    ports = [free_port()]
    while len(ports) < 2:                       # two picks may give the same free port
        ports = sorted({*ports, free_port()})
    argv = [sys.executable, "-m", "cli", "serve", "fold-graphs", "--root", str(root), "--datasets", "r2r",
            "--limit", str(FOLD_LIMIT), "--ports", ",".join(map(str, ports)), "--heap", "512m",
            "--pagecache", "128m", "--quiet"]
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    with serve_subprocess(argv, ports[0], env=env, ready_path="/readyz", timeout_s=900, what="serve fold-graphs"):
        _ready(f"http://127.0.0.1:{ports[1]}")
        yield FoldGraphs({A: f"http://127.0.0.1:{ports[0]}", B: f"http://127.0.0.1:{ports[1]}"}, root)
    for fold in (A, B):
        graph = fold_graph(root, fold, heap="512m", pagecache="128m")
        try:
            assert graph.server.running_pid() is None                # SIGTERM stopped its server
            assert build_fold(graph, DATA_DIR, [Dataset.R2R], EmbeddingConfig(_env_file=None),  # type: ignore[call-arg]
                              limit=FOLD_LIMIT, progress=False) is None   # already built: nothing loaded again
        finally:
            graph.server.stop()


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
