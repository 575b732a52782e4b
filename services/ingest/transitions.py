"""NEXT and frequencies from step sequences: one pure computation for both load paths.

The Cypher loader feeds it the STEP relationships read back from the graph (so NEXT always matches
what is stored); the bulk import feeds it the rows it is about to write.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field
from itertools import pairwise
from typing import NamedTuple

from kg_schema.graph import Dataset, concept_uid

StepRow = tuple[int, str, str]  # (position, event uid, concept key)


class NextCounts(NamedTuple):
    """NEXT relationships one dataset's load wrote."""

    event_next: int
    concept_next: int


@dataclass
class Transitions:
    event_next: Counter[tuple[str, str]] = field(default_factory=Counter)
    concept_next: Counter[tuple[str, str]] = field(default_factory=Counter)
    event_freq: Counter[str] = field(default_factory=Counter)
    concept_freq: Counter[str] = field(default_factory=Counter)
    concept_events: dict[str, set[str]] = field(default_factory=lambda: defaultdict(set))

    def event_next_rows(self) -> list[dict]:
        return next_rows(self.event_next)

    def concept_next_rows(self) -> list[dict]:
        return next_rows(self.concept_next)

    def concept_rows(self) -> list[dict]:
        """{uid, n, events}: how often each concept occurs and how many events it has."""
        return [{"uid": u, "n": n, "events": len(self.concept_events[u])} for u, n in sorted(self.concept_freq.items())]


def count_transitions(dataset: Dataset, sequences: Iterable[list[StepRow]]) -> Transitions:
    """Each sequence is one task's steps in any order; consecutive steps (by position) give NEXT."""
    out = Transitions()
    for steps in sequences:
        steps = sorted(steps)
        for _, event, concept in steps:
            cuid = concept_uid(dataset, concept)
            out.event_freq[event] += 1
            out.concept_freq[cuid] += 1
            out.concept_events[cuid].add(event)
        for (_, a, ca), (_, b, cb) in pairwise(steps):
            out.event_next[(a, b)] += 1
            out.concept_next[(concept_uid(dataset, ca), concept_uid(dataset, cb))] += 1
    return out


def next_rows(counts: Counter[tuple[str, str]]) -> list[dict]:
    """{a, b, count, probability}, probability = count over all NEXT counts leaving a; sorted."""
    out_totals: Counter[str] = Counter()
    for (a, _), n in counts.items():
        out_totals[a] += n
    return [{"a": a, "b": b, "count": n, "probability": n / out_totals[a]} for (a, b), n in sorted(counts.items())]
