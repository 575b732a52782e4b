"""Does what the graph knows about where a concept ends recognise where a step ends, in houses it
has not seen?

For every step of a split's R2R or REVERIE tasks (as ingest reads them: the same sub-instructions,
the same aligned end viewpoint), the viewpoints of the task's path are the candidates and the
step's end the positive. Each candidate is scored by
- `graph`: the sum, over the object names REVERIE's boxes annotate there, of their share in the
  step's concept's ENDS_NEAR (`GET /v1/concepts/{key}/ends` of a kg_api whose graph holds none of
  the split's tasks or houses: the leak guard refuses it otherwise);
- `words`: how many of those object names the step's own text mentions (what an agent that reads
  the instruction already has);
- `both`: words, with graph breaking its ties.
The figure is the AUC of the positive against the path's other viewpoints (ties count one half),
over all steps and over the last steps (the goal) apart; 0.5 is chance.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from evaluation.leak_guard import refuse_loads
from kg_schema.alignment import spans
from kg_schema.errors import BadInput
from kg_schema.graph import Dataset
from kg_schema.instructions import words
from kg_schema.records import TaskRecord
from kg_schema.viewpoint_objects import BBOX_DIR, object_names
from services.ingest.normalize import concept_key
from services.ingest.readers import read_dataset
from services.kg_api.client import KgApiClient, KgApiError, KgApiNotFound, RetryPolicy

SCORERS = ("graph", "words", "both")
Scores = dict[str, float]  # object name -> share


@dataclass
class _Auc:
    pairs: float = 0.0
    wins: float = 0.0
    steps: int = 0

    def add(self, positive: float, negatives: Iterable[float]) -> None:
        self.steps += 1
        for n in negatives:
            self.pairs += 1
            self.wins += 1.0 if positive > n else 0.5 if positive == n else 0.0

    @property
    def value(self) -> float | None:
        return self.wins / self.pairs if self.pairs else None


@dataclass
class _Tally:
    all: dict[str, _Auc] = field(default_factory=lambda: {s: _Auc() for s in SCORERS})
    last: dict[str, _Auc] = field(default_factory=lambda: {s: _Auc() for s in SCORERS})


def _scorers(names: tuple[str, ...], shares: Scores, text_words: set[str]) -> dict[str, float]:
    graph = sum(shares.get(n, 0.0) for n in names)
    mentioned = sum(1 for n in names if set(n.split()) <= text_words)
    return {"graph": graph, "words": float(mentioned), "both": mentioned + graph / (1.0 + len(names))}


def probe(records: Iterable[TaskRecord], concept_shares: Callable[[str, str], Scores],
          names_at: Callable[[str, str], tuple[str, ...]]) -> dict[str, Any]:
    """The AUCs over `records` (see the module docstring); `concept_shares(dataset, key)` gives a
    concept's end objects' shares (empty when the graph has no such concept)."""
    tally, concepts, known = _Tally(), set(), 0
    for rec in records:
        if rec.path is None or rec.scan is None or len(rec.path) < 2:
            continue
        ends = [end for _, end in spans([s.n_actions or 0 for s in rec.subtasks])]
        at = [names_at(rec.scan, vp) for vp in rec.path]
        for i, (sub, end) in enumerate(zip(rec.subtasks, ends, strict=True)):
            key = concept_key(rec.dataset, sub)
            shares = concept_shares(rec.dataset.value, key)
            concepts.add(key)
            known += bool(shares)
            text = set(words(sub.text.lower()))
            scored = [_scorers(names, shares, text) for names in at]
            for s in SCORERS:
                others = [c[s] for j, c in enumerate(scored) if j != end]
                tally.all[s].add(scored[end][s], others)
                if i == len(rec.subtasks) - 1:
                    tally.last[s].add(scored[end][s], others)
    steps = tally.all["graph"].steps
    return {"steps": steps, "last_steps": tally.last["graph"].steps, "concepts": len(concepts),
            "steps_with_known_concept": known,
            "auc": {s: tally.all[s].value for s in SCORERS}, "auc_last": {s: tally.last[s].value for s in SCORERS}}


def run_end_probe(data_dir: Path, dataset: str, split: str, kg_url: str, limit: int | None = None) -> dict[str, Any]:
    if dataset not in ("r2r", "reverie"):
        raise BadInput(f"eval ends: dataset must be r2r or reverie, got {dataset!r}")
    bbox = Path(data_dir) / BBOX_DIR
    if not bbox.is_dir():
        raise BadInput(f"eval ends: no REVERIE boxes at {bbox}")
    with KgApiClient(kg_url, timeout=60, retry=RetryPolicy(overload_wait_s=300.0)) as kg:
        try:
            refuse_loads(kg.stats().loads, ("r2r", "reverie"), split, kg_url)
        except KgApiError as exc:
            raise BadInput(f"kg_api at {kg_url}: /v1/stats failed: {exc}") from exc
        cache: dict[tuple[str, str], Scores] = {}

        def shares(ds: str, key: str) -> Scores:
            if (ds, key) not in cache:
                try:
                    ends = kg.concept_ends(key, ds).ends
                    cache[(ds, key)] = {o.name: o.share for o in ends.objects}
                except KgApiNotFound:  # a concept the graph has never seen
                    cache[(ds, key)] = {}
            return cache[(ds, key)]

        records, _ = read_dataset(Dataset(dataset), Path(data_dir), split, limit=limit)
        result = probe(records, shares, lambda scan, vp: object_names(bbox, scan, vp))
    return {"dataset": dataset, "split": split, "kg_url": kg_url, **result}


def format_probe(result: dict[str, Any]) -> str:
    lines = [f"{result['dataset']} {result['split']}: {result['steps']:,} steps ({result['last_steps']:,} last), "
             f"{result['concepts']:,} concepts, {result['steps_with_known_concept']:,} steps whose concept the graph "
             "knows",
             f"{'scorer':<8}{'AUC all steps':>15}{'AUC last step':>15}"]
    for s in SCORERS:
        a, b = result["auc"][s], result["auc_last"][s]
        lines.append(f"{s:<8}{'-' if a is None else f'{a:.3f}':>15}{'-' if b is None else f'{b:.3f}':>15}")
    return "\n".join(lines)
