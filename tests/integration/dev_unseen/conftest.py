"""Fixtures of the dev-unseen tests: a graph the real ingest builds from slices of the three datasets'
train-fit split, the real kg_api and planner over HTTP, and a tiny action model trained on train-fit."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import neo4j
import pytest

from evaluation.nav_priors import train_priors
from kg_schema.graph import Dataset
from kg_schema.settings import EmbeddingConfig
from kg_schema.splits import TRAIN_FIT
from services.agent.nav_model.training import TrainConfig, train
from services.ingest.pipeline import ingest
from tests.conftest import DATA_DIR, Neo4jServer, reset_graph
from tests.integration.planner.planner_harness import serve_kg_api, serve_planner

FIT_LIMIT = {Dataset.ALFRED: 80, Dataset.R2R: 60, Dataset.REVERIE: 60}  # tasks per dataset


@pytest.fixture(scope="package")
def fit_kg_url(session_driver: neo4j.Driver, neo4j_server: Neo4jServer) -> Iterator[str]:
    reset_graph(session_driver, neo4j_server.database)
    emb = EmbeddingConfig(_env_file=None)  # type: ignore[call-arg]
    for dataset, limit in FIT_LIMIT.items():
        ingest(session_driver, neo4j_server.database, DATA_DIR, [dataset], TRAIN_FIT, emb, limit=limit,
               progress=False)
    with serve_kg_api(neo4j_server) as url:
        yield url


@pytest.fixture(scope="package")
def fit_planner_url(fit_kg_url: str) -> Iterator[str]:
    with serve_planner(fit_kg_url, None) as url:  # navigation reads no ALFRED plan model
        yield url


def tiny_checkpoint(out: Path, split: str) -> Path:
    priors = {"r2r": train_priors(DATA_DIR, "r2r", split).as_dict()}
    train(TrainConfig(data_dir=DATA_DIR, out=out, datasets=("r2r",), split=split, epochs=1, dagger_rounds=0,
                      max_episodes=60, seed=0, progress=False, priors=priors))
    return out


@pytest.fixture(scope="package")
def fit_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_checkpoint(tmp_path_factory.mktemp("fit") / "fit.pt", TRAIN_FIT)
