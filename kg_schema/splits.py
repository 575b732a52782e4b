"""Split names across the datasets, and the development splits carved from `train`.

ALFRED names its evaluation splits valid_*, R2R/REVERIE val_*; every reader (ingest's and the
navigator's) accepts both spellings.

Three splits are carved from `train`, pairwise disjoint, so that every choice can be judged without
the benchmarks' evaluation splits (docs/evaluation.md, "Splits"):
- `dev-unseen`: whole environments held out, the stand-in for valid_unseen / val_unseen. ALFRED:
  every trajectory of the floor plans in `ALFRED_DEV_UNSEEN_FLOOR_PLANS`; R2R and REVERIE: every
  record of the Matterport3D scans in `VLN_DEV_UNSEEN_SCANS` (the same houses for both, so a fused
  graph never holds one).
- `train-holdout`: records held out in seen environments, the stand-in for valid_seen / val_seen.
  ALFRED: the trajectories whose `<task folder>/<trial folder>` id hashes to 0 mod 20 (sha1);
  R2R / REVERIE: the path records holding the first 600 instructions of the train file. Both less
  the dev-unseen environments.
- `train-fit`: the rest of train, what development graphs, plan models, checkpoints and priors are
  built from.
- `train-fit-a` / `train-fit-b`: train-fit halved by environment (`fold_of`), for cross-fitting: a
  feature a model reads from the graph is computed for a step in one half from the other half's graph,
  so that at training, as in an unseen house, it never holds the step's own house.

The environment lists were drawn once and are fixed here: `random.Random(2024)`, ALFRED 3 floor
plans from each room kind's sorted train floor plans in the order kitchens, living rooms, bedrooms,
bathrooms (12 of 108, as 10% of 27 per kind rounds to 3); R2R/REVERIE 8 scans sampled from the
sorted 60 scans that both train files hold. `tests/unit/ingest/test_splits.py` redraws them from the data.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Sequence
from typing import Any

_TO_VAL = {"valid_seen": "val_seen", "valid_unseen": "val_unseen"}
_TO_VALID = {v: k for k, v in _TO_VAL.items()}

TRAIN = "train"
DEV_UNSEEN = "dev-unseen"
TRAIN_HOLDOUT = "train-holdout"
TRAIN_FIT = "train-fit"
CARVED_SPLITS = (DEV_UNSEEN, TRAIN_HOLDOUT, TRAIN_FIT)  # each carved from TRAIN; pairwise disjoint
TRAIN_FIT_FOLDS = ("train-fit-a", "train-fit-b")         # TRAIN_FIT halved by environment

SPLIT_SEED = 2024
ALFRED_DEV_UNSEEN_FLOOR_PLANS = frozenset(f"FloorPlan{n}" for n in (
    6, 18, 26,        # kitchens (1-30)
    207, 210, 221,    # living rooms (201-230)
    316, 327, 328,    # bedrooms (301-330)
    410, 426, 428,    # bathrooms (401-430)
))
VLN_DEV_UNSEEN_SCANS = frozenset((
    "B6ByNegPMKs", "D7G3Y4RVNrH", "JeFG25nYj2p", "ULsKaCPVFJR",
    "VLzqgDo317F", "ac26ZMwG7aT", "kEZ7cmS4wCh", "uNb9QFRL6hY",
))
ALFRED_HOLDOUT_MODULUS = 20
VLN_HOLDOUT_INSTRUCTIONS = 600


def vln_split(split: str) -> str:
    """R2R/REVERIE file name of a split: `valid_seen` -> `val_seen`, `valid_unseen` -> `val_unseen`."""
    return _TO_VAL.get(split, split)


def alfred_split(split: str) -> str:
    """ALFRED folder name of a split: `val_seen` -> `valid_seen`, `val_unseen` -> `valid_unseen`."""
    return _TO_VALID.get(split, split)


def source_split(split: str) -> str:
    """The split whose files a split is read from: `train` for the carved ones, else itself."""
    return TRAIN if split in CARVED_SPLITS or split in TRAIN_FIT_FOLDS else split


def _parts(split: str) -> frozenset[str]:
    """The disjoint pieces a split is made of: train of all the carved ones, train-fit of its folds."""
    if split == TRAIN:
        return frozenset((DEV_UNSEEN, TRAIN_HOLDOUT, *TRAIN_FIT_FOLDS))
    if split == TRAIN_FIT:
        return frozenset(TRAIN_FIT_FOLDS)
    return frozenset((split,))


def splits_overlap(a: str, b: str) -> bool:
    """Whether two split names share records: the same split, a carved split and `train`, or a fold
    and train-fit. The carved splits are pairwise disjoint, and so are the two folds. Spellings
    (`val_seen` / `valid_seen`) are one split."""
    a, b = vln_split(a), vln_split(b)
    if a == b:
        return True
    return source_split(a) == source_split(b) and bool(_parts(a) & _parts(b))


# --- environments ---

def environment_kind(dataset: str) -> str:
    """What an environment is called in a dataset: ALFRED floor plans, Matterport3D scans."""
    return "floor plan" if str(dataset) == "alfred" else "scan"


def alfred_floor_plan(task_folder: str) -> str:
    """`FloorPlan<n>` of an ALFRED task folder (`pick_and_place_simple-Apple-None-Fridge-6` -> FloorPlan6)."""
    tail = task_folder.rsplit("-", 1)[-1]
    return f"FloorPlan{int(tail)}" if tail.isdigit() else ""


def held_out_environments(dataset: str, split: str) -> frozenset[str]:
    """The environments that no model evaluated on `split` may have seen: dev-unseen's, else none."""
    if split != DEV_UNSEEN:
        return frozenset()
    return ALFRED_DEV_UNSEEN_FLOOR_PLANS if str(dataset) == "alfred" else VLN_DEV_UNSEEN_SCANS


def leaked_environments(dataset: str, split: str, environments: Iterable[str]) -> list[str]:
    """The environments of `split` among `environments` (sorted): what makes a model unfit for it."""
    held = held_out_environments(dataset, split)
    return sorted(held.intersection(environments))


# --- the carve ---

def fold_of(environment: str) -> str:
    """The train-fit fold of an environment (a scan or floor plan): by the parity of its name's sha1."""
    digest = int(hashlib.sha1(environment.encode("utf-8")).hexdigest()[:8], 16)
    return TRAIN_FIT_FOLDS[digest % 2]


def in_split(carved: str, environment: str, split: str) -> bool:
    """Whether a train record of carved split `carved` in `environment` belongs to `split` (a carved
    split or a fold of train-fit)."""
    if split in TRAIN_FIT_FOLDS:
        return carved == TRAIN_FIT and fold_of(environment) == split
    return carved == split


def alfred_carved_split(traj_id: str) -> str:
    """The carved split an ALFRED train trajectory `<task folder>/<trial folder>` belongs to."""
    if alfred_floor_plan(traj_id.split("/", 1)[0]) in ALFRED_DEV_UNSEEN_FLOOR_PLANS:
        return DEV_UNSEEN
    digest = int(hashlib.sha1(traj_id.encode("utf-8")).hexdigest()[:8], 16)
    return TRAIN_HOLDOUT if digest % ALFRED_HOLDOUT_MODULUS == 0 else TRAIN_FIT


def vln_carved_splits(items: Sequence[Any]) -> list[str]:
    """The carved split of each R2R/REVERIE train path record, in file order. A record that is not an
    object with a scan falls to train-fit, whose reader then reports it as malformed."""
    out, seen_instructions = [], 0
    for item in items:
        is_obj = isinstance(item, dict)
        scan = item.get("scan") if is_obj else None
        instructions = item.get("instructions") if is_obj else None
        n = len(instructions) if isinstance(instructions, list) else 0
        in_prefix = seen_instructions < VLN_HOLDOUT_INSTRUCTIONS
        seen_instructions += n
        if scan in VLN_DEV_UNSEEN_SCANS:
            out.append(DEV_UNSEEN)
        elif in_prefix and n:
            out.append(TRAIN_HOLDOUT)
        else:
            out.append(TRAIN_FIT)
    return out


def vln_items_of(items: Sequence[Any], split: str) -> list[Any]:
    """The path records of `split` among the train file's `items` (all of them for a split not carved)."""
    if source_split(split) != TRAIN or split == TRAIN:
        return list(items)
    return [item for item, s in zip(items, vln_carved_splits(items), strict=True)
            if in_split(s, str(item.get("scan", "")) if isinstance(item, dict) else "", split)]
