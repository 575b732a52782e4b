"""The development splits carved from train (kg_schema.splits): the environment lists follow from
their rule and seed, the carve holds whole environments, and the counts stay as documented."""

from __future__ import annotations

import json
import random
from collections import Counter
from pathlib import Path

import pytest

from kg_schema.paths import DEFAULT_DATA_DIR
from kg_schema.splits import (
    ALFRED_DEV_UNSEEN_FLOOR_PLANS,
    CARVED_SPLITS,
    DEV_UNSEEN,
    SPLIT_SEED,
    TRAIN_FIT,
    TRAIN_FIT_FOLDS,
    TRAIN_HOLDOUT,
    VLN_DEV_UNSEEN_SCANS,
    VLN_HOLDOUT_INSTRUCTIONS,
    alfred_carved_split,
    alfred_floor_plan,
    fold_of,
    splits_overlap,
    vln_carved_splits,
)
from services.agent.nav_split import read_episodes
from services.ingest.readers import read_all

ALFRED_TRAIN = DEFAULT_DATA_DIR / "alfred" / "json_2.1.0" / "train"
ROOM_KINDS = (range(1, 31), range(201, 231), range(301, 331), range(401, 431))
# Records (ALFRED annotations, R2R/REVERIE instructions) per carved split, as docs/evaluation.md states them.
COUNTS = {
    "alfred": {DEV_UNSEEN: 2341, TRAIN_HOLDOUT: 891, TRAIN_FIT: 17793},
    "r2r": {DEV_UNSEEN: 1992, TRAIN_HOLDOUT: 520, TRAIN_FIT: 11527},
    "reverie": {DEV_UNSEEN: 1147, TRAIN_HOLDOUT: 546, TRAIN_FIT: 8773},
}


def _train_items(dataset: str) -> list[dict]:
    name = "r2r/R2R_train.json" if dataset == "r2r" else "reverie/REVERIE_train.json"
    return json.loads((DEFAULT_DATA_DIR / name).read_text())


def test_the_environment_lists_follow_from_their_rule_and_seed() -> None:
    rng = random.Random(SPLIT_SEED)
    plans = sorted({int(alfred_floor_plan(t.name)[len("FloorPlan"):]) for t in ALFRED_TRAIN.iterdir()})
    drawn = [n for kind in ROOM_KINDS for n in sorted(rng.sample([p for p in plans if p in kind], 3))]
    assert {f"FloorPlan{n}" for n in drawn} == ALFRED_DEV_UNSEEN_FLOOR_PLANS
    both = sorted({i["scan"] for i in _train_items("r2r")} & {i["scan"] for i in _train_items("reverie")})
    assert set(random.Random(SPLIT_SEED).sample(both, 8)) == VLN_DEV_UNSEEN_SCANS


def test_the_carved_splits_are_pairwise_disjoint_and_each_overlaps_train() -> None:
    for a in CARVED_SPLITS:
        assert splits_overlap(a, "train") and splits_overlap("train", a)
        assert all(not splits_overlap(a, b) for b in CARVED_SPLITS if b != a)
    assert not splits_overlap(DEV_UNSEEN, "val_seen")


def test_alfred_dev_unseen_holds_whole_floor_plans() -> None:
    by_split: dict[str, set[str]] = {s: set() for s in CARVED_SPLITS}
    for task in ALFRED_TRAIN.iterdir():
        for trial in task.iterdir():
            by_split[alfred_carved_split(f"{task.name}/{trial.name}")].add(alfred_floor_plan(task.name))
    assert by_split[DEV_UNSEEN] == ALFRED_DEV_UNSEEN_FLOOR_PLANS
    assert not by_split[DEV_UNSEEN] & (by_split[TRAIN_FIT] | by_split[TRAIN_HOLDOUT])
    assert len(by_split[TRAIN_FIT]) == 108 - 12  # every other train floor plan is seen in train-fit


@pytest.mark.parametrize("dataset", ["r2r", "reverie"])
def test_vln_dev_unseen_holds_whole_scans_and_the_holdout_is_the_file_prefix(dataset: str) -> None:
    items = _train_items(dataset)
    carved = vln_carved_splits(items)
    scans = {s: {i["scan"] for i, c in zip(items, carved, strict=True) if c == s} for s in CARVED_SPLITS}
    assert scans[DEV_UNSEEN] == VLN_DEV_UNSEEN_SCANS  # every dev-unseen house, and only those
    assert not scans[DEV_UNSEEN] & (scans[TRAIN_FIT] | scans[TRAIN_HOLDOUT])
    before = 0
    for item, split in zip(items, carved, strict=True):
        in_prefix = before < VLN_HOLDOUT_INSTRUCTIONS
        before += len(item["instructions"])
        assert (split == TRAIN_HOLDOUT) == (in_prefix and item["scan"] not in VLN_DEV_UNSEEN_SCANS)


@pytest.mark.parametrize("dataset", ["alfred", "r2r", "reverie"])
def test_every_reader_gives_the_documented_counts_and_no_record_twice(dataset: str) -> None:
    ids: Counter[str] = Counter()
    for split in CARVED_SPLITS:
        records, report = read_all(dataset, DEFAULT_DATA_DIR, split)
        assert report.records == COUNTS[dataset][split], (dataset, split)
        assert {r.split for r in records} == {split}
        ids.update(r.source_id for r in records)
        envs = {r.scene or r.scan for r in records}
        held = ALFRED_DEV_UNSEEN_FLOOR_PLANS if dataset == "alfred" else VLN_DEV_UNSEEN_SCANS
        assert (envs <= held) if split == DEV_UNSEEN else not envs & held
    train, _ = read_all(dataset, DEFAULT_DATA_DIR, "train")
    assert ids == Counter(r.source_id for r in train)  # a partition of train's tasks


@pytest.mark.parametrize("dataset", ["r2r", "reverie"])
def test_the_navigator_reads_the_same_carve(dataset: str) -> None:
    for split in CARVED_SPLITS:
        episodes, errors = read_episodes(Path(DEFAULT_DATA_DIR), dataset, split)
        assert not errors and len(episodes) == COUNTS[dataset][split]
        tasks, _ = read_all(dataset, DEFAULT_DATA_DIR, split)
        assert {e.instr_id for e in episodes} == {t.source_id for t in tasks}


def test_the_folds_overlap_train_fit_and_train_but_not_each_other_or_the_held_out_splits() -> None:
    a, b = TRAIN_FIT_FOLDS
    for fold in TRAIN_FIT_FOLDS:
        assert splits_overlap(fold, TRAIN_FIT) and splits_overlap(TRAIN_FIT, fold)
        assert splits_overlap(fold, "train") and splits_overlap(fold, fold)
        assert not splits_overlap(fold, DEV_UNSEEN) and not splits_overlap(fold, TRAIN_HOLDOUT)
        assert not splits_overlap(fold, "val_seen")
    assert not splits_overlap(a, b)


@pytest.mark.parametrize("dataset", ["alfred", "r2r", "reverie"])
def test_the_folds_partition_train_fit_by_whole_environments(dataset: str) -> None:
    fit, _ = read_all(dataset, DEFAULT_DATA_DIR, TRAIN_FIT)
    envs: dict[str, set[str]] = {}
    ids: Counter[str] = Counter()
    for fold in TRAIN_FIT_FOLDS:
        records, _ = read_all(dataset, DEFAULT_DATA_DIR, fold)
        assert records and {r.split for r in records} == {fold}
        envs[fold] = {r.scene or r.scan for r in records}
        assert all(fold_of(e) == fold for e in envs[fold])
        ids.update(r.source_id for r in records)
    assert not envs[TRAIN_FIT_FOLDS[0]] & envs[TRAIN_FIT_FOLDS[1]]
    assert ids == Counter(r.source_id for r in fit)  # a partition of train-fit's tasks
