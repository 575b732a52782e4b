"""From task records to the rows the loader writes: deduplicated events, concepts, tasks with steps.

Pure and deterministic: the same records give the same rows in the same order, which is what makes
re-ingest converge to the same graph.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from kg_schema.graph import Dataset, concept_uid, event_uid, task_uid
from kg_schema.records import Subtask, TaskRecord
from services.ingest.normalize import concept_key, normalise_text


@dataclass
class EventRow:
    uid: str
    dataset: str
    norm: str
    text: str = ""
    concept_uid: str = ""
    concept: str = ""
    action: str | None = None
    args: list[str] | None = None
    _surface: Counter = field(default_factory=Counter, repr=False)
    _structured: Counter = field(default_factory=Counter, repr=False)

    def props(self) -> dict:
        return {"uid": self.uid, "dataset": self.dataset, "norm": self.norm, "text": self.text,
                "concept": self.concept, "action": self.action, "args": self.args}


@dataclass
class ConceptRow:
    uid: str
    dataset: str
    key: str
    action: str | None

    def props(self) -> dict:
        return {"uid": self.uid, "dataset": self.dataset, "key": self.key, "action": self.action}


@dataclass
class TaskRow:
    uid: str
    dataset: str
    split: str
    source_id: str
    text: str
    scan: str | None
    task_type: str | None
    steps: list[dict]  # {i, event_uid, text, n_actions, action, args, source_i, end_objects}
    scene: str | None = None

    def props(self) -> dict:
        return {"uid": self.uid, "dataset": self.dataset, "split": self.split, "source_id": self.source_id,
                "text": self.text, "scan": self.scan, "task_type": self.task_type, "scene": self.scene,
                "n_steps": len(self.steps)}


@dataclass
class GraphRows:
    events: dict[str, EventRow] = field(default_factory=dict)
    concepts: dict[str, ConceptRow] = field(default_factory=dict)
    tasks: list[TaskRow] = field(default_factory=list)


def _structured_key(sub: Subtask) -> tuple[str | None, tuple[str, ...] | None]:
    return sub.action, tuple(sub.args) if sub.args is not None else None


def build_rows(records: Iterable[TaskRecord]) -> GraphRows:
    rows = GraphRows()
    seen_tasks: set[str] = set()
    for rec in records:
        dataset = Dataset(rec.dataset)
        uid = task_uid(dataset, rec.split, rec.source_id)
        if uid in seen_tasks:  # the same record twice in one input is one task
            continue
        seen_tasks.add(uid)
        steps: list[dict[str, Any]] = []
        for i, sub in enumerate(rec.subtasks):
            norm = normalise_text(sub.text)
            if not norm:
                continue
            euid = event_uid(dataset, norm)
            event = rows.events.get(euid)
            if event is None:
                event = rows.events[euid] = EventRow(euid, dataset.value, norm)
            event._surface[sub.text.strip()] += 1
            event._structured[_structured_key(sub)] += 1
            # The step keeps its own subgoal: an event is deduplicated on text, and its action/args
            # are the most common among its steps, not necessarily this one's.
            steps.append({"i": len(steps), "event_uid": euid, "text": sub.text.strip(),
                          "n_actions": sub.n_actions, "action": sub.action,
                          "args": list(sub.args) if sub.args is not None else None, "source_i": i,
                          "end_objects": list(sub.end_objects) if sub.end_objects is not None else None})
        rows.tasks.append(TaskRow(uid, dataset.value, rec.split, rec.source_id, rec.text.strip(),
                                  rec.scan, rec.task_type, steps, rec.scene))
    for event in rows.events.values():
        _settle(event, rows)
    return rows


def _most_common(counter: Counter[Any]) -> Any:
    # Highest count, ties broken by the smallest value, so the choice never depends on input order.
    return min(counter.items(), key=lambda kv: (-kv[1], repr(kv[0])))[0]


def _settle(event: EventRow, rows: GraphRows) -> None:
    event.text = str(_most_common(event._surface))
    structured: tuple[str | None, tuple[str, ...] | None] = _most_common(event._structured)
    action, args = structured
    event.action, event.args = action, list(args) if args is not None else None
    sub = Subtask(text=event.text, action=action, args=args)
    event.concept = concept_key(event.dataset, sub)
    event.concept_uid = concept_uid(event.dataset, event.concept)
    if event.concept_uid not in rows.concepts:
        rows.concepts[event.concept_uid] = ConceptRow(event.concept_uid, event.dataset, event.concept, action)
