"""Metrics on hand-computed examples."""

from __future__ import annotations

import pytest

from services.agent.metrics import (
    alfred_episode,
    alfred_summary,
    nav_success,
    oracle_success,
    path_weight,
    path_weighted,
    spl,
    trajectory_length,
    vln_episode,
    vln_summary,
)


@pytest.mark.parametrize(("expert", "agent", "expected"),
                         [(10, 20, 0.5), (10, 10, 1.0), (10, 5, 1.0), (0, 0, 1.0), (0, 4, 0.0)])
def test_path_weight(expert: float, agent: float, expected: float) -> None:
    assert path_weight(expert, agent) == expected


def test_path_weight_rejects_negative() -> None:
    with pytest.raises(ValueError):
        path_weight(-1, 3)


def test_alfred_episode() -> None:
    assert alfred_episode(2, 4, 10, 25) == {"SR": 0.0, "GC": 0.5, "PLWSR": 0.0, "PLWGC": 0.2}
    assert alfred_episode(4, 4, 10, 8) == {"SR": 1.0, "GC": 1.0, "PLWSR": 1.0, "PLWGC": 1.0}
    assert alfred_episode(3, 3, 30, 40)["PLWSR"] == pytest.approx(0.75)
    with pytest.raises(ValueError):
        alfred_episode(5, 4, 10, 10)


def test_alfred_summary_is_the_official_aggregation() -> None:
    episodes = [
        {"environment": "env", "completed": 3, "total": 3, "expert_path_length": 10, "path_length": 20},
        {"environment": "env", "completed": 1, "total": 4, "expert_path_length": 30, "path_length": 30},
    ]
    out = alfred_summary(episodes)
    assert out["episodes"] == 2
    assert out["environment"] == ["env"]
    assert out["SR"] == 0.5
    assert out["GC"] == pytest.approx(4 / 7)                        # micro: (3 + 1) / (3 + 4)
    assert out["PLWSR"] == pytest.approx((1 * 0.5 * 10 + 0) / 40)   # 0.125
    assert out["PLWGC"] == pytest.approx((1 * 0.5 * 10 + 0.25 * 1 * 30) / 40)  # 0.3125
    with pytest.raises(ValueError):
        alfred_summary([])


def test_vln_helpers() -> None:
    assert trajectory_length([2.0, 3.5, 1.5]) == 7.0
    assert nav_success(2.99) == 1.0
    assert nav_success(3.0) == 0.0      # R2R eval.py: nav_error < error_margin, strict
    assert spl(1.0, 10.0, 12.0) == pytest.approx(10 / 12)
    assert spl(0.0, 10.0, 12.0) == 0.0
    assert oracle_success([5.0, 2.0, 4.0]) == 1.0
    assert oracle_success([5.0, 4.0]) == 0.0
    assert oracle_success([5.0, 3.0]) == 0.0  # strict, as eval.py's oracle_errors < error_margin


def test_vln_episode_and_summary() -> None:
    a = vln_episode(path_length=12.0, shortest_length=10.0, final_distance=2.5)
    assert a == {"TL": 12.0, "NE": 2.5, "SR": 1.0, "SPL": pytest.approx(10 / 12), "OSR": 1.0}
    b = vln_episode(path_length=8.0, shortest_length=10.0, final_distance=5.0,
                    distances_along_path=[7, 1.0, 5])
    assert (b["SR"], b["SPL"], b["OSR"]) == (0.0, 0.0, 1.0)
    c = vln_episode(path_length=8.0, shortest_length=10.0, final_distance=5.0, oracle=False)
    assert c["OSR"] == 0.0
    out = vln_summary([a, b])
    assert out == {"episodes": 2, "TL": 10.0, "NE": 3.75, "SR": 0.5, "SPL": pytest.approx(5 / 12), "OSR": 1.0}
    assert path_weighted(0.5, 10, 20) == 0.25


def test_the_scan_bootstrap_resamples_whole_scans():
    from services.agent.metrics import cluster_bootstrap

    values = [1.0] * 10 + [0.0] * 10
    assert cluster_bootstrap(values, ["a"] * 20) is None                 # one house: no interval
    lo, hi = cluster_bootstrap(values, ["a"] * 10 + ["b"] * 10)          # two houses, all or nothing
    assert lo == 0.0 and hi == 1.0
    lo, hi = cluster_bootstrap(values, ["a", "b"] * 10)                  # each house half right
    assert lo == hi == 0.5
    assert cluster_bootstrap(values, ["a", "b"] * 10, seed=3) == cluster_bootstrap(values, ["a", "b"] * 10, seed=3)
