"""Split names across the datasets: ALFRED names its evaluation splits valid_*, R2R/REVERIE val_*;
every reader (ingest's and the navigator's) accepts both spellings."""

from __future__ import annotations

_TO_VAL = {"valid_seen": "val_seen", "valid_unseen": "val_unseen"}
_TO_VALID = {v: k for k, v in _TO_VAL.items()}


def vln_split(split: str) -> str:
    """R2R/REVERIE file name of a split: `valid_seen` -> `val_seen`, `valid_unseen` -> `val_unseen`."""
    return _TO_VAL.get(split, split)


def alfred_split(split: str) -> str:
    """ALFRED folder name of a split: `val_seen` -> `valid_seen`, `val_unseen` -> `valid_unseen`."""
    return _TO_VALID.get(split, split)
