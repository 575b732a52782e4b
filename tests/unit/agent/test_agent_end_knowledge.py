"""The graph's expected end objects on the learned model's choices: the bonus, the pooling, the modes."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from kg_schema.errors import BadInput
from services.agent.end_knowledge import GraphEndKnowledge, expected_score, toward_expected_ends
from services.agent.environments.mp3d_graph import NavCandidate, NavObservation
from services.agent.nav_model.features import STOP


def _obs() -> NavObservation:
    cands = (NavCandidate(0, 0.0, 0.0, 2.0, False, ("sofa",)), NavCandidate(1, 1.0, 0.0, 2.0, False, ("sink", "towel")))
    return NavObservation(cands, ("bed",), moves=1, moves_left=10)


def test_the_bonus_goes_to_the_moves_and_the_stop_whose_objects_were_expected():
    probs = np.zeros(STOP + 1)
    probs[0], probs[1], probs[STOP] = 0.5, 0.3, 0.2
    out = toward_expected_ends(probs, _obs(), {"sink": 0.5, "towel": 0.2, "bed": 0.1}, weight=0.5)
    assert out[0] == 0.5 and out[1] == pytest.approx(0.3 + 0.5 * 0.7) and out[STOP] == pytest.approx(0.2 + 0.05)
    assert probs[1] == 0.3                                            # the input is left as it was
    assert toward_expected_ends(probs, _obs(), {}, 0.5) is probs      # nothing known: nothing changes
    assert toward_expected_ends(probs, _obs(), {"sink": 1.0}, 0.0) is probs
    assert expected_score(("sink", "towel"), {"sink": 0.9, "towel": 0.8}) == 1.0  # capped


def _hit(score: float, objects: dict[str, float] | None) -> SimpleNamespace:
    ends = None if objects is None else SimpleNamespace(objects=[SimpleNamespace(name=n, share=s)
                                                                 for n, s in objects.items()])
    return SimpleNamespace(score=score, ends=ends)


def test_similar_subtasks_are_pooled_by_similarity_and_asked_once():
    knowledge = GraphEndKnowledge("http://127.0.0.1:9", "reverie", fused=False)
    asked: list[str] = []

    def retrieve(text: str, **kw: object) -> SimpleNamespace:
        asked.append(text)
        assert kw["ends"] is True and kw["mode"] == "separate" and kw["dataset"] == "reverie"
        return SimpleNamespace(hits=[_hit(0.75, {"sink": 1.0}), _hit(0.25, {"sink": 0.5, "towel": 1.0})])

    knowledge._client = SimpleNamespace(retrieve=retrieve)  # type: ignore[assignment]
    assert knowledge("walk to  the sink") == pytest.approx({"sink": 0.875, "towel": 0.25})
    assert knowledge("walk to the sink") == pytest.approx({"sink": 0.875, "towel": 0.25})
    assert asked == ["walk to the sink"]


@pytest.mark.parametrize("mode", ["base", "planD"])
def test_the_modes_without_the_graph_refuse_it(mode: str, tmp_path):
    from evaluation.nav import NavEvalOptions, _with_end_knowledge

    opts = NavEvalOptions(data_dir=tmp_path, dataset="r2r", split="dev-unseen", mode=mode, end_weight=0.3,
                          kg_url="http://127.0.0.1:9")
    with pytest.raises(BadInput, match="end_weight reads the graph"):
        _with_end_knowledge(SimpleNamespace(end_knowledge=None), opts)  # type: ignore[arg-type]


def test_prefetching_asks_in_batches_and_gives_what_one_by_one_gives():
    knowledge = GraphEndKnowledge("http://127.0.0.1:9", "reverie", fused=False)
    batches: list[list[dict]] = []

    def retrieve_batch(queries: list[dict]) -> list[SimpleNamespace]:
        batches.append(queries)
        assert all(q["ends"] is True and q["mode"] == "separate" and q["dataset"] == "reverie" for q in queries)
        return [SimpleNamespace(hits=[_hit(0.75, {"sink": 1.0}), _hit(0.25, {"towel": 1.0})]) for _ in queries]

    def retrieve(text: str, **kw: object) -> SimpleNamespace:
        raise AssertionError(f"{text!r} was prefetched")

    knowledge._client = SimpleNamespace(retrieve_batch=retrieve_batch, retrieve=retrieve)  # type: ignore[assignment]
    knowledge.prefetch(["walk to the sink", "walk to  the sink", "go to the bed", "open the door", ""], batch=2)
    assert [len(b) for b in batches] == [2, 1]                         # 3 distinct texts, 2 per request
    assert knowledge("open the door") == pytest.approx({"sink": 0.75, "towel": 0.25})
    knowledge.prefetch(["go to the bed"])
    assert len(batches) == 2                                           # known texts are not asked again
