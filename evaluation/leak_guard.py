"""The leak guard: an evaluation refuses what was built from the records or environments it scores.

By name, a graph load, plan model, checkpoint or set of priors built from a split that shares
records with the evaluated one is refused (`kg_schema.splits.splits_overlap`). By environment, an
evaluation on `dev-unseen` also refuses any of them whose recorded floor plans (ALFRED) or scans
(R2R, REVERIE) include one of dev-unseen's, and any that does not record its environments (built
before they were recorded), since it cannot be checked.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Protocol

from kg_schema.errors import BadInput
from kg_schema.splits import environment_kind, held_out_environments, leaked_environments, splits_overlap


class SplitLeak(BadInput):
    """The evaluated split's tasks or environments are in what the agent or planner learnt from."""


class LoadLike(Protocol):
    uid: str
    dataset: str | None
    split: str | None
    status: str | None
    environments: list[str] | None


def refuse_environments(what: str, dataset: str, split: str, environments: Iterable[str] | None) -> None:
    """Raise SplitLeak when `what` (a graph load, a plan model, a checkpoint, priors) was built from
    one of `split`'s held-out environments, or does not say what it was built from."""
    if not held_out_environments(dataset, split):
        return
    kind = environment_kind(dataset)
    if environments is None:
        raise SplitLeak(f"split {split}: {what} does not record the {kind}s it was built from, so it cannot be "
                        f"checked against {split}'s held-out {kind}s: rebuild it")
    leaked = leaked_environments(dataset, split, environments)
    if leaked:
        more = f" (and {len(leaked) - 1} more)" if len(leaked) > 1 else ""
        raise SplitLeak(f"split {split}: {what} was built from {kind} {leaked[0]}{more}, which {split} holds out")


def leaking_loads(loads: Sequence[LoadLike], datasets: Iterable[str], split: str) -> list[LoadLike]:
    """The loads of the given datasets whose split shares records with `split`."""
    wanted = {str(d) for d in datasets}
    return [ld for ld in loads if (ld.dataset or "").lower() in wanted
            and ld.split is not None and splits_overlap(ld.split, split)]


def refuse_loads(loads: Sequence[LoadLike], datasets: Iterable[str], split: str, where: str) -> None:
    """Both checks on every load of a graph (`/v1/stats` loads) of the given datasets: by split
    name, then by environment. R2R and REVERIE share houses, so a navigation split checks both."""
    wanted = [str(d) for d in datasets]
    bad = leaking_loads(loads, wanted, split)
    if bad:
        names = ", ".join(f"{ld.uid or '?'} (dataset {ld.dataset}, split {ld.split}, {ld.status})" for ld in bad)
        raise SplitLeak(f"the graph at {where} holds tasks of the evaluated split {split}: load {names}")
    for load in loads:
        dataset = (load.dataset or "").lower()
        if dataset in wanted:
            refuse_environments(f"the graph at {where} (load {load.uid})", dataset, split, load.environments)
