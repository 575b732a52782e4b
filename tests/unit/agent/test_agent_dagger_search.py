"""`--dagger-search`: REVERIE's whole-goal DAgger rollouts run for the move budget and R is
relabelled by progress toward the viewpoints that see the target; off, the rows are today's."""

from __future__ import annotations

import random
from typing import Any

import numpy as np
import pytest

from kg_schema.errors import BadInput
from kg_schema.instructions import RuleExtractor
from services.agent.backtracking import r_labels
from services.agent.environments.mp3d_graph import Mp3dGraphEnvironment, Mp3dWorld
from services.agent.nav_model.features import STOP
from services.agent.nav_model.training import (
    NONE,
    Samples,
    TrainConfig,
    Unit,
    _r_label,
    dagger_rollouts,
    distance_to_any,
    is_target_search,
    next_hop_any,
    search_r_labels,
    success_viewpoints,
    units_of,
)
from services.agent.nav_split import read_episodes
from tests.unit.agent.conftest import DATA_DIR

needs_data = pytest.mark.skipif(not (DATA_DIR / "reverie" / "REVERIE_train.json").is_file(),
                                reason="needs the REVERIE data")


def test_search_r_labels_count_progress_moves_and_off_moves_in_a_row() -> None:
    # distances to the nearest success viewpoint: before the first move, then after each move
    d = [5.0, 4.0, 4.0, 3.0, 3.5, 3.6, 2.0, 2.0]
    #        prog  off  prog  off  off  prog  off
    assert search_r_labels(d, 2) == pytest.approx([0.75, 0.25, 1.0, 0.25, 0.0, 1.0, 0.25])
    assert search_r_labels(d, 3) == pytest.approx([0.5 + 1 / 6, 0.5 - 1 / 6, 0.5 + 2 / 6, 0.5 - 1 / 6,
                                                   0.5 - 2 / 6, 1.0, 0.5 - 1 / 6])
    assert search_r_labels([1.0], 2) == []
    # At a success viewpoint (distance 0) any move is off; an unreachable target is never progress.
    assert search_r_labels([0.0, 1.0, 0.0], 2) == pytest.approx([0.25, 0.75])
    assert search_r_labels([np.inf, np.inf], 2) == pytest.approx([0.25])


class _Feat:
    """Encodes a step as its observation (the scripted policy reads the candidates)."""

    def step(self, o: Any, *_: Any, **__: Any) -> Any:
        return o


def _scripted(seed: int) -> Any:
    """A policy that never stops: one candidate, chosen by a seeded generator, gets all the mass."""
    rng = random.Random(seed)

    def policy(o: Any) -> np.ndarray:
        probs = np.zeros(STOP + 1)
        probs[rng.randrange(len(o.candidates))] = 1.0
        return probs

    return policy


def _rollout(world: Mp3dWorld, ep: Any, unit: Unit, search: bool, seed: int, late_r_only: bool = False) -> Samples:
    rows = Samples()
    dagger_rollouts(_scripted(seed), _Feat(), Mp3dGraphEnvironment(world, max_moves=15), [(ep, unit)],
                    random.Random(0), rows, False, {"reverie": 2, "r2r": 3}, greedy=True, search=search,
                    late_r_only=late_r_only)
    return rows


@pytest.fixture(scope="module")
def world() -> Mp3dWorld:
    return Mp3dWorld(DATA_DIR)


@needs_data
def test_search_rollouts_run_the_budget_and_label_r_by_progress_to_the_target(world: Mp3dWorld) -> None:
    episodes = read_episodes(DATA_DIR, "reverie", "train")[0][:12]
    env = Mp3dGraphEnvironment(world, max_moves=15)
    late_progress = 0
    for k, ep in enumerate(episodes):
        whole = Unit(ep.instruction, 0, len(ep.path) - 1)
        assert is_target_search(ep, whole)
        rows = _rollout(world, ep, whole, True, k)
        assert len(rows) == 15 and set(rows.kind) == {2}      # the whole budget, not edges + 3
        targets = success_viewpoints(world, ep, whole)
        env.reset(ep)
        graph = env.state.graph
        dist = [distance_to_any(graph, ep.path[0], targets)]
        for act, taken, s in zip(rows.act, rows.taken, rows.s, strict=True):
            assert act == next_hop_any(env, targets)
            dest = env.state.neighbours[taken]
            assert s == float(dest in targets)
            dist.append(distance_to_any(graph, dest, targets))
            env.move(taken)
        assert rows.r == pytest.approx(search_r_labels(dist, 2))
        late_progress += sum(r > 0.5 for r in rows.r[6:])
    assert late_progress > 0     # moves 7-15 that go closer read as progress (the path rule: always off)


@needs_data
def test_flag_off_and_other_units_keep_todays_rows(world: Mp3dWorld) -> None:
    reverie = read_episodes(DATA_DIR, "reverie", "train")[0][:8]
    r2r = read_episodes(DATA_DIR, "r2r", "train")[0][:8]
    pos, neg = r_labels(2, True), r_labels(2, False)
    for k, ep in enumerate(reverie):
        whole = Unit(ep.instruction, 0, len(ep.path) - 1)
        rows = _rollout(world, ep, whole, False, k)
        # Off: edges + 3 moves, R by the paper's rule along the annotated path.
        assert len(rows) == len(ep.path) - 1 + 3
        env = Mp3dGraphEnvironment(world, max_moves=15)
        env.reset(ep)
        along = {vp: j for j, vp in enumerate(ep.path)}
        at = off = 0
        for taken, r in zip(rows.taken, rows.r, strict=True):
            dest = env.state.neighbours[taken]
            if along.get(dest, -1) > at:
                at, off = along[dest], 0
                assert r == pytest.approx(_r_label(pos, at, True))
            else:
                off += 1
                assert r == pytest.approx(_r_label(neg, off, False))
            env.move(taken)
        # The flag changes nothing but REVERIE's whole goals: its pieces and R2R's units are identical.
        pieces = [*units_of(ep, RuleExtractor())[1][1:], Unit("x", 0, 1)]
        for u in pieces:
            assert not is_target_search(ep, u)
            a, b = _rollout(world, ep, u, False, k), _rollout(world, ep, u, True, k)
            assert (a.act, a.taken, a.s, a.r, a.kind) == (b.act, b.taken, b.s, b.r, b.kind)
    for k, ep in enumerate(r2r):
        for u in units_of(ep, RuleExtractor())[1]:
            assert not is_target_search(ep, u)
            a, b = _rollout(world, ep, u, False, k), _rollout(world, ep, u, True, k)
            assert (a.act, a.taken, a.s, a.r, a.kind) == (b.act, b.taken, b.s, b.r, b.kind)


def test_the_option_is_off_by_default_and_read_from_the_cli() -> None:
    import argparse

    from cli import train as cli_train

    assert TrainConfig(data_dir=DATA_DIR, out=DATA_DIR / "x.pt").dagger_search is False
    with pytest.raises(BadInput, match="dagger_search_late"):
        TrainConfig(data_dir=DATA_DIR, out=DATA_DIR / "x.pt", dagger_search_late="R only")
    parser = argparse.ArgumentParser()
    cli_train.register(parser.add_subparsers())
    base = ["train", "action-model", "--out", "x.pt"]
    assert parser.parse_args(base).dagger_search is False
    assert parser.parse_args([*base, "--dagger-search"]).dagger_search is True
    assert parser.parse_args(base).dagger_search_late == "all"
    assert parser.parse_args([*base, "--dagger-search", "--dagger-search-late", "r"]).dagger_search_late == "r"


def _stopper(o: Any) -> np.ndarray:
    """A policy that always wants to stop (most mass on STOP, a little on each candidate)."""
    probs = np.zeros(STOP + 1)
    probs[[c.index for c in o.candidates]] = 0.01
    probs[STOP] = 1.0
    return probs


@needs_data
def test_search_rollouts_stop_only_where_the_agent_may(world: Mp3dWorld) -> None:
    from services.agent.heuristic_model import landmark_match
    from services.agent.nav_model.target_words import read_target

    episodes = read_episodes(DATA_DIR, "reverie", "train")[0][:12]
    longer = 0
    for ep in episodes:
        whole = Unit(ep.instruction, 0, len(ep.path) - 1)
        head = read_target(ep.instruction).head
        for search in (False, True):
            rows = Samples()
            env = Mp3dGraphEnvironment(world, max_moves=15)
            dagger_rollouts(_stopper, _Feat(), env, [(ep, whole)], random.Random(0), rows, False,
                            {"reverie": 2, "r2r": 3}, greedy=True, search=search)
            if not search or not head:
                assert rows.taken == [STOP]          # off (or no readable target): the policy's STOP
                continue
            # On: STOP is taken only where the objects around name the target, else the budget runs.
            for row, taken in zip(rows.rows, rows.taken, strict=True):
                named = landmark_match((head,), row.around) > 0
                assert (taken == STOP) == named
            assert rows.taken[-1] == STOP or len(rows) == 15
            longer += len(rows) > 1
    assert longer > 0


@needs_data
def test_late_r_only_drops_the_action_label_past_edges_plus_three_and_keeps_s_and_r(world: Mp3dWorld) -> None:
    for k, ep in enumerate(read_episodes(DATA_DIR, "reverie", "train")[0][:8]):
        whole = Unit(ep.instruction, 0, len(ep.path) - 1)
        full, late = _rollout(world, ep, whole, True, k), _rollout(world, ep, whole, True, k, late_r_only=True)
        usual = len(ep.path) - 1 + 3
        assert (late.taken, late.s, late.r) == (full.taken, full.s, full.r)
        assert late.act[:usual] == full.act[:usual]
        assert late.act[usual:] == [NONE] * (len(full) - usual) and len(full) > usual
    # Only the search's late moves: without --dagger-search the flag changes nothing.
    ep = read_episodes(DATA_DIR, "reverie", "train")[0][0]
    whole = Unit(ep.instruction, 0, len(ep.path) - 1)
    assert _rollout(world, ep, whole, False, 0, late_r_only=True).act == _rollout(world, ep, whole, False, 0).act
