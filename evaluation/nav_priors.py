"""What the agent takes from the train split: D_avg (for the backtracking window W) and the
heuristic's moves per clause, measured with ingest's readers as the graph's STEP n_actions hold them.
Here, above the agent, because the agent may not read ingest (the layer rule); `eventkg eval nav` and
`eventkg train action-model` hand the figures to it."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from kg_schema.errors import BadInput
from kg_schema.instructions import RuleExtractor
from services.agent.nav_split import read_episodes
from services.ingest.readers.r2r import read_r2r
from services.ingest.readers.reverie import read_reverie


@dataclass(frozen=True)
class TrainPriors:
    d_avg: float              # mean path edges per extracted subtask (the graph's STEP n_actions)
    moves_per_clause: float   # mean path edges per extracted clause of the instruction the agent follows
    skipped: tuple[str, ...]  # the split's records that could not be read, one line each
    environments: frozenset[str] = frozenset()  # the scans they were measured on (the leak guard's)

    def as_dict(self) -> dict[str, float]:
        return {"d_avg": self.d_avg, "moves_per_clause": self.moves_per_clause}


@lru_cache(maxsize=8)
def train_priors(data_dir: Path, dataset: str, split: str = "train") -> TrainPriors:
    """D_avg = mean path edges per extracted subtask, as the graph's STEP n_actions hold it (the
    project's reader); moves_per_clause = mean path edges per extracted clause of the instruction
    the agent follows (R2R: the route paragraph, the same as D_avg; REVERIE: the coarse goal)."""
    reader = read_r2r if dataset == "r2r" else read_reverie
    tasks, report = reader(Path(data_dir), split)
    subtasks = edges = 0
    scans: set[str] = set()
    for task in tasks:
        scans.add(task.scan or "")
        subtasks += len(task.subtasks)
        edges += sum(int(s.n_actions or 0) for s in task.subtasks)
    if subtasks == 0:
        raise BadInput(f"no {dataset} {split} subtasks under {data_dir} to measure D_avg")
    d_avg = edges / subtasks
    if dataset == "r2r":
        return TrainPriors(d_avg, d_avg, tuple(report.skipped), frozenset(scans - {""}))
    extractor = RuleExtractor()
    episodes, errors = read_episodes(Path(data_dir), dataset, split)
    clauses = goal_edges = 0
    for ep in episodes:
        clauses += max(1, len(extractor.split(ep.instruction)))
        goal_edges += len(ep.path) - 1
        scans.add(ep.scan)
    return TrainPriors(d_avg, goal_edges / max(1, clauses), tuple(report.skipped) + tuple(errors),
                       frozenset(scans - {""}))
