"""What an event looks like when it is done: the object classes where its steps end, and how long
they last. One pure computation from the steps, for events and for their concepts.

A step's end objects come from its reader (`Subtask.end_objects`: ALFRED's subgoal objects and
receptacles; R2R and REVERIE the names REVERIE's boxes annotate at the viewpoint where the aligned
share of the path ends). A concept pools the steps of all its events, which is what lets the
knowledge reach an instruction the graph has never seen. Like NEXT, it is recomputed from every STEP
of a dataset at the end of each load, so a re-run converges.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import NamedTuple

from kg_schema.graph import DURATION_CAP, ENDS_KEPT, Dataset, concept_uid

SOURCES = {Dataset.ALFRED: "alfred subgoal objects and receptacles",
           Dataset.R2R: "reverie boxes at the aligned end viewpoint",
           Dataset.REVERIE: "reverie boxes at the aligned end viewpoint"}


class StepEnd(NamedTuple):
    event: str                          # event uid
    concept: str                        # concept key
    n_actions: int | None
    end_objects: tuple[str, ...] | None  # None: not known for this step


@dataclass
class _Tally:
    objects: Counter[str] = field(default_factory=Counter)
    known: int = 0                      # steps whose end objects are known
    durations: Counter[int] = field(default_factory=Counter)
    actions: int = 0                    # their actions summed, uncapped (the mean's numerator)

    def add(self, step: StepEnd) -> None:
        if step.end_objects is not None:
            self.known += 1
            self.objects.update(set(step.end_objects))
        if step.n_actions is not None and step.n_actions >= 0:
            self.durations[min(step.n_actions, DURATION_CAP)] += 1
            self.actions += step.n_actions

    def node_row(self, uid: str, source: str) -> dict:
        n = sum(self.durations.values())
        counts = [self.durations.get(k, 0) for k in range(max(self.durations, default=-1) + 1)]
        mean = self.actions / n if n else None
        return {"uid": uid, "known": self.known, "source": source, "duration_counts": counts,
                "duration_mean": mean}

    def end_rows(self, uid: str) -> list[dict]:
        top = sorted(self.objects.items(), key=lambda kv: (-kv[1], kv[0]))[:ENDS_KEPT]
        return [{"a": uid, "name": name, "count": c, "share": c / self.known} for name, c in top]


@dataclass
class EndKnowledge:
    events: dict[str, _Tally] = field(default_factory=lambda: defaultdict(_Tally))
    concepts: dict[str, _Tally] = field(default_factory=lambda: defaultdict(_Tally))
    source: str = ""

    def names(self) -> list[str]:
        """Every object class an ENDS_NEAR row points at, sorted."""
        return sorted({r["name"] for rows in (self.event_end_rows(), self.concept_end_rows()) for r in rows})

    def event_rows(self) -> list[dict]:
        return [t.node_row(uid, self.source) for uid, t in sorted(self.events.items())]

    def concept_rows(self) -> list[dict]:
        return [t.node_row(uid, self.source) for uid, t in sorted(self.concepts.items())]

    def event_end_rows(self) -> list[dict]:
        return [r for uid, t in sorted(self.events.items()) for r in t.end_rows(uid)]

    def concept_end_rows(self) -> list[dict]:
        return [r for uid, t in sorted(self.concepts.items()) for r in t.end_rows(uid)]


def count_ends(dataset: Dataset, steps: Iterable[StepEnd]) -> EndKnowledge:
    out = EndKnowledge(source=SOURCES[dataset])
    for step in steps:
        out.events[step.event].add(step)
        out.concepts[concept_uid(dataset, step.concept)].add(step)
    return out
