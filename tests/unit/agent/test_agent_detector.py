"""The seeded detector over REVERIE's boxes: its rates as stated (measured on train viewpoints), the
same draws for the same seed, names changed and nothing else, and scoring untouched; and the training
augmentation that leaves names out afresh on every observation."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from evaluation.nav import NavEvalOptions, run_nav_evaluation
from kg_schema.errors import BadInput
from kg_schema.paths import DEFAULT_DATA_DIR
from services.agent.environments.detector import DetectorNoise, ObjectDropout
from services.agent.environments.mp3d_graph import Mp3dGraphEnvironment, Mp3dWorld
from tests.unit.agent.nav_world import write_world
from tests.unit.agent.test_agent_nav_loop import episode


def _train_viewpoints(limit: int = 1500) -> list[tuple[str, str]]:
    items = json.loads((DEFAULT_DATA_DIR / "reverie" / "REVERIE_train.json").read_text())
    seen: dict[tuple[str, str], None] = {}
    for item in items:
        for vp in item["path"]:
            seen[(item["scan"], vp)] = None
        if len(seen) >= limit:
            break
    return list(seen)


def test_the_rates_are_the_stated_ones_on_reverie_train() -> None:
    world = Mp3dWorld(DEFAULT_DATA_DIR)
    noise = DetectorNoise(miss=0.3, swap=0.1, seed=0)
    detect = noise.for_world(world)
    total = missed = swapped = 0
    for scan, vp in _train_viewpoints():
        truth = {o.obj_id: o for o in world.objects(scan, vp)}
        seen = {o.obj_id: o for o in detect(scan, vp, tuple(truth.values()))}
        total += len(truth)
        missed += len(truth) - len(seen)
        swapped += sum(seen[i].name != truth[i].name for i in seen)
    assert total > 3000
    assert abs(missed / total - 0.3) < 0.03 and abs(swapped / total - 0.1) < 0.02


def test_the_draws_repeat_for_a_seed_and_change_names_only() -> None:
    world = Mp3dWorld(DEFAULT_DATA_DIR)
    scan, vp = next((s, v) for s, v in _train_viewpoints() if len(world.objects(s, v)) >= 8)
    truth = world.objects(scan, vp)
    first = DetectorNoise(seed=3).for_world(world)(scan, vp, truth)
    assert first == DetectorNoise(seed=3).for_world(world)(scan, vp, truth)
    assert any(DetectorNoise(seed=s).for_world(world)(scan, vp, truth) != first for s in range(4, 10))
    by_id = {o.obj_id: o for o in truth}
    for obj in first:  # a kept object keeps its id and its views; only a swap renames it, to a house name
        assert obj.views == by_id[obj.obj_id].views
        assert obj.name == by_id[obj.obj_id].name or obj.name in world.house_names(scan)
    assert DetectorNoise(miss=0.0, swap=0.0).for_world(world)(scan, vp, truth) == truth
    with pytest.raises(ValueError):
        DetectorNoise(miss=0.8, swap=0.3)


def test_the_environment_shows_the_detector_and_scores_the_boxes(tmp_path: Path) -> None:
    data = write_world(tmp_path)
    world = Mp3dWorld(data)
    blind = Mp3dGraphEnvironment(world, detector=DetectorNoise(miss=1.0, swap=0.0).for_world(world))
    seeing = Mp3dGraphEnvironment(world)
    ep = episode(dataset="reverie")
    assert seeing.reset(ep).around and blind.reset(ep).around == ()
    for env in (seeing, blind):  # the same walk to the goal: REVERIE's success reads the boxes either way
        env.reset(ep)
        for vp in ep.path[1:]:
            env.move(env.state.neighbours.index(vp))
    assert seeing.measure()["SR"] == blind.measure()["SR"] == 1.0


def test_eval_nav_runs_with_the_detector_and_says_so(tmp_path: Path) -> None:
    data = write_world(tmp_path)
    out = run_nav_evaluation(NavEvalOptions(data_dir=data, dataset="reverie", split="val_seen", observation="detector",
                                            detector_miss=0.5, progress=False, baselines=False))
    assert out["observation"] == "detector" and out["config"]["detector_miss"] == 0.5 and out["episodes"] >= 1
    with pytest.raises(BadInput, match="give observation detector too"):
        NavEvalOptions(data_dir=data, dataset="reverie", split="val_seen", detector_miss=0.5)


def test_object_dropout_leaves_objects_out_at_its_rate_afresh_and_changes_nothing_else() -> None:
    world = Mp3dWorld(DEFAULT_DATA_DIR)
    views = [(s, v, world.objects(s, v)) for s, v in _train_viewpoints()]
    drop = ObjectDropout(0.3, seed=1)
    total = kept = 0
    for scan, vp, truth in views:
        out = drop(scan, vp, truth)
        assert [o for o in truth if o in out] == list(out) and set(out) <= set(truth)  # kept as they were, in order
        total, kept = total + len(truth), kept + len(out)
    assert total > 3000 and abs(1 - kept / total - 0.3) < 0.03
    scan, vp, truth = next(x for x in views if len(x[2]) >= 8)
    assert len({drop(scan, vp, truth) for _ in range(6)}) > 1  # the same viewpoint looks different per visit
    first, second = ObjectDropout(0.3, seed=1), ObjectDropout(0.3, seed=1)  # a seed repeats the whole run
    assert [first(*x) for x in views] == [second(*x) for x in views]
    assert [first(*x) for x in views] != [ObjectDropout(0.3, seed=2)(*x) for x in views]
    assert ObjectDropout(0.0)(scan, vp, truth) == truth
    with pytest.raises(ValueError):
        ObjectDropout(1.0)
