"""Graph features of the learned model: what the step encodes from the graph's expected end objects,
the cross-fitting that gives them at training, a checkpoint that reads them, and the modes it runs in."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any, ClassVar

import numpy as np
import pytest

from kg_schema.errors import BadInput
from kg_schema.splits import TRAIN_FIT, TRAIN_FIT_FOLDS, fold_of
from services.agent import end_knowledge
from services.agent.end_knowledge import CrossFitEnds, expected_score
from services.agent.environments.mp3d_graph import NavCandidate, NavEpisode, NavObservation
from services.agent.nav_model.checkpoint import load_checkpoint
from services.agent.nav_model.features import (
    GEOM,
    SCALARS,
    UNUSED_INDEX,
    Featurizer,
    StepInput,
)
from services.agent.nav_model.model import LearnedActionModel
from services.agent.nav_model.text import Vocabulary
from services.agent.nav_model.training import TrainConfig, train
from tests.unit.agent.conftest import DATA_DIR

ENDS = {"sink": 0.5, "towel": 0.25, "bed": 0.125}


def _obs() -> NavObservation:
    cands = (NavCandidate(0, 0.0, 0.0, 2.0, False, ("sofa",)),
             NavCandidate(1, 1.0, 0.0, 2.0, False, ("sink", "towel")))
    return NavObservation(cands, ("bed", "sink"), moves=1, moves_left=10)


def _featurizer(graph: bool) -> Featurizer:
    return Featurizer(Vocabulary.build(["walk to the sink"], ["sofa", "sink", "towel", "bed"]), {"r2r": 1.4},
                      graph=graph)


def test_a_graph_featurizer_reads_each_candidates_and_the_surroundings_share_of_the_expected_ends() -> None:
    row = _featurizer(True).step(_obs(), "walk to the sink", "walk to the sink", [], "r2r", ends=ENDS)
    assert row.geom.shape == (2, GEOM) and len(row.scalars) == SCALARS + 1
    assert row.geom[0, UNUSED_INDEX] == 0.0                                       # a sofa was not expected
    assert row.geom[1, UNUSED_INDEX] == pytest.approx(expected_score(("sink", "towel"), ENDS)) == 0.75
    assert row.scalars[SCALARS] == pytest.approx(0.625)                           # bed + sink around
    nothing = _featurizer(True).step(_obs(), "walk to the sink", "walk to the sink", [], "r2r", ends={})
    assert nothing.geom[:, UNUSED_INDEX].tolist() == [0.0, 0.0] and nothing.scalars[SCALARS] == 0.0
    with pytest.raises(ValueError, match="expected end objects"):
        _featurizer(True).step(_obs(), "walk to the sink", "walk to the sink", [], "r2r")


def test_a_featurizer_without_graph_features_encodes_as_before_and_ignores_the_ends() -> None:
    plain = _featurizer(False)
    step = StepInput(_obs(), "walk to the sink", "walk to the sink", (), "r2r", ends=ENDS)
    with_ends, without = plain.encode(step), plain.step(_obs(), "walk to the sink", "walk to the sink", [], "r2r")
    assert len(with_ends.scalars) == SCALARS and not with_ends.geom[:, UNUSED_INDEX].any()
    assert np.array_equal(with_ends.geom, without.geom) and np.array_equal(with_ends.scalars, without.scalars)
    graph = _featurizer(True).step(_obs(), "walk to the sink", "walk to the sink", [], "r2r", ends=ENDS)
    # Everything else of the step is the same numbers.
    rest = [i for i in range(GEOM) if i != UNUSED_INDEX]
    assert np.array_equal(graph.geom[:, rest], without.geom[:, rest])
    assert np.array_equal(graph.scalars[:SCALARS], without.scalars)


def _episode(scan: str, dataset: str = "r2r") -> NavEpisode:
    return NavEpisode(dataset=dataset, instr_id="1_0", scan=scan, path=("a", "b"), heading=0.0,
                      instruction="walk to the sink")


def _scan_of(fold: str) -> str:
    return next(s for s in (f"scan{i}" for i in range(100)) if fold_of(s) == fold)


class _FakeGraph:
    made: ClassVar[list[tuple[str, str | None]]] = []

    def __init__(self, url: str, dataset: str, fused: bool = True, k: int = 5) -> None:
        assert not fused and k == 3
        self.url, self.dataset = url, dataset
        _FakeGraph.made.append((url, dataset))

    def __call__(self, text: str) -> dict[str, float]:
        return {self.url: 1.0}

    def close(self) -> None:
        pass


def test_cross_fitting_reads_a_step_from_the_graph_of_the_other_fold(monkeypatch: pytest.MonkeyPatch) -> None:
    checked: list[tuple[str, str, str]] = []
    monkeypatch.setattr(end_knowledge, "_refuse_overlap", lambda url, fold, serves: checked.append((url, fold, serves)))
    monkeypatch.setattr(end_knowledge, "GraphEndKnowledge", _FakeGraph)
    a, b = TRAIN_FIT_FOLDS
    ends = CrossFitEnds({a: "http://a", b: "http://b"}, k=3)
    assert sorted(checked) == [("http://a", a, b), ("http://b", b, a)]
    assert ends(_episode(_scan_of(a)), "walk to the sink") == {"http://b": 1.0}
    assert ends(_episode(_scan_of(b)), "walk to the sink") == {"http://a": 1.0}
    assert ends(_episode(_scan_of(b), "reverie"), "go to the sink") == {"http://a": 1.0}
    assert sorted(_FakeGraph.made[-3:]) == [("http://a", "r2r"), ("http://a", "reverie"), ("http://b", "r2r")]
    with pytest.raises(BadInput, match="a kg_api per train-fit fold"):
        CrossFitEnds({a: "http://a"})


def _stats(*loads: tuple[str, str]) -> Any:
    return SimpleNamespace(loads=[SimpleNamespace(dataset=d, split=s) for d, s in loads])


@pytest.mark.parametrize(("loads", "error"), [
    ((("r2r", "train-fit-a"), ("reverie", "train-fit-a"), ("alfred", "train")), None),
    ((("r2r", "train-fit-a"), ("reverie", "train-fit")), "holds reverie train-fit"),
    ((("r2r", "train"),), "holds r2r train"),
    ((("r2r", "train-fit-b"),), "holds r2r train-fit-b"),
    ((("alfred", "train-fit-a"),), "holds no R2R or REVERIE load"),
])
def test_a_folds_graph_must_hold_nothing_of_the_fold_it_serves(monkeypatch: pytest.MonkeyPatch,
                                                                loads: tuple, error: str | None) -> None:
    class Client:
        def __init__(self, url: str, timeout: float) -> None:
            pass

        def stats(self) -> Any:
            return _stats(*loads)

        def close(self) -> None:
            pass

    monkeypatch.setattr(end_knowledge, "KgApiClient", Client)
    if error is None:
        end_knowledge._refuse_overlap("http://a", "train-fit-a", "train-fit-b")
    else:
        with pytest.raises(BadInput, match=error):
            end_knowledge._refuse_overlap("http://a", "train-fit-a", "train-fit-b")


class _FixedEnds:
    """Cross-fitting stand-in: every subtask expects the same two objects at its end."""

    def __init__(self, urls: dict[str, str], k: int = 5) -> None:
        assert sorted(urls) == sorted(TRAIN_FIT_FOLDS)

    def __call__(self, episode: NavEpisode, subtask: str) -> dict[str, float]:
        return {"door": 0.5, "chair": 0.25}

    def prefetch(self, units: Any) -> None:
        assert all(isinstance(ep, NavEpisode) and text for ep, text in units)

    def close(self) -> None:
        pass


def test_a_model_trained_with_graph_features_reads_them_at_run_time(monkeypatch: pytest.MonkeyPatch,
                                                                    tmp_path: Path) -> None:
    from services.agent.environments.mp3d_graph import Mp3dGraphEnvironment, Mp3dWorld
    from services.agent.nav_model import training
    from services.agent.nav_split import read_episodes

    monkeypatch.setattr(training, "CrossFitEnds", _FixedEnds)
    out = tmp_path / "graph.pt"
    card = train(TrainConfig(data_dir=DATA_DIR, out=out, datasets=("r2r",), split=TRAIN_FIT, epochs=1,
                             dagger_rounds=1, dagger_units=10, max_episodes=30, seed=0, progress=False,
                             graph_features={f: f"http://{f}" for f in TRAIN_FIT_FOLDS}, graph_k=3,
                             priors={"r2r": {"d_avg": 1.39, "moves_per_clause": 1.39}}))
    assert card["graph_features"] == {"cross_fit": {f: f"http://{f}" for f in TRAIN_FIT_FOLDS}, "k": 3}
    assert load_checkpoint(out).graph_features
    model = LearnedActionModel.load(out, "r2r")
    assert model.reads_graph and model.featurizer.graph
    env = Mp3dGraphEnvironment(Mp3dWorld(DATA_DIR))
    ep, obs = next((e, o) for e in read_episodes(DATA_DIR, "r2r", TRAIN_FIT)[0]
                   for o in [env.reset(e)] if o.around and any(c.objects for c in o.candidates))
    with pytest.raises(ValueError, match="expected end objects"):
        model.outputs(obs, ep.instruction, ep.instruction, [])       # the graph's answer is missing
    outputs = {}
    seen = dict.fromkeys([*obs.around, *(o for c in obs.candidates for o in c.objects)], 1.0)
    for name, shares in (("none", {}), ("all", seen)):
        model.end_knowledge = lambda _text, s=shares: s               # type: ignore[misc]
        outputs[name] = model.outputs(obs, ep.instruction, ep.instruction, [])[0]
    assert not np.allclose(outputs["none"], outputs["all"])           # the inputs reach the network


def test_graph_features_train_on_train_fit_only(tmp_path: Path) -> None:
    with pytest.raises(BadInput, match="cross-fitted over train-fit's two folds"):
        TrainConfig(data_dir=DATA_DIR, out=tmp_path / "x.pt", split="train",
                    graph_features={f: "http://x" for f in TRAIN_FIT_FOLDS})


@pytest.mark.parametrize("mode", ["base", "planD"])
def test_a_checkpoint_with_graph_features_runs_only_where_the_graph_reaches_the_agent(mode: str,
                                                                                      tmp_path: Path) -> None:
    from evaluation.nav import NavEvalOptions, _with_end_knowledge

    opts = NavEvalOptions(data_dir=tmp_path, dataset="r2r", split="dev-unseen", mode=mode, model="g.pt",
                          kg_url="http://127.0.0.1:9")
    with pytest.raises(BadInput, match=r"trained with --graph-features.*use planS or planF; its base and planD"):
        _with_end_knowledge(SimpleNamespace(end_knowledge=None, reads_graph=True), opts)  # type: ignore[arg-type]
    plain = SimpleNamespace(end_knowledge=None, reads_graph=False)
    assert _with_end_knowledge(plain, opts) is plain  # type: ignore[arg-type]
