"""Writing graph rows to Neo4j in UNWIND batches; deriving NEXT and the end knowledge from STEP.

Resumable by construction: events are upserted; a task is written with all its steps in one
transaction and skipped when already present; NEXT, frequencies and what events end near
(ENDS_NEAR, durations) are recomputed from the STEP relationships at the end of every load. A load
killed at any point and run again converges to the graph a clean load gives.
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Iterator, Sequence
from typing import Any

import neo4j

from kg_schema import cypher
from kg_schema.db import run_autocommit
from kg_schema.graph import Dataset
from services.ingest.end_knowledge import StepEnd, count_ends
from services.ingest.progress import QUIET, BuildProgress
from services.ingest.transitions import NextCounts, StepRow, count_transitions


def batches(items: Sequence, size: int) -> Iterator[Sequence]:
    for start in range(0, len(items), size):
        yield items[start:start + size]


class Loader:
    def __init__(self, driver: neo4j.Driver, database: str, batch_size: int = 2000,
                 progress: BuildProgress = QUIET):
        self.driver = driver
        self.database = database
        self.batch_size = batch_size
        self.progress = progress
        self.timings: dict[str, float] = defaultdict(float)

    def run(self, query: str, **params: Any) -> None:
        self.driver.execute_query(query, params, database_=self.database)

    def _write(self, query: str, rows: list[dict], **params: Any) -> None:
        self.run(query, rows=rows, **params)

    def _read(self, query: str, **params: Any) -> list[neo4j.Record]:
        records, _, _ = self.driver.execute_query(query, params, database_=self.database,
                                                  routing_=neo4j.RoutingControl.READ)
        return records

    def _bar(self, total: int, desc: str) -> Any:
        return self.progress.bar(total, f"{desc} written", unit="row")

    def existing_events(self, dataset: Dataset) -> dict[str, str]:
        """uid -> text of events that already carry an embedding."""
        return {r["uid"]: r["text"] for r in self._read(cypher.EXISTING_EVENTS, dataset=dataset.value)}

    def existing_tasks(self, dataset: Dataset, split: str) -> set[str]:
        return {r["uid"] for r in self._read(cypher.EXISTING_TASKS, dataset=dataset.value, split=split)}

    def write_events(self, dataset: Dataset, rows: list[dict]) -> None:
        t0 = time.perf_counter()
        with self._bar(len(rows), f"{dataset.value}: events") as bar:
            for batch in batches(rows, self.batch_size):
                self._write(cypher.UPSERT_EVENTS[dataset], list(batch))
                bar.update(len(batch))
        self.timings["load"] += time.perf_counter() - t0

    def write_tasks(self, dataset: Dataset, rows: list[dict]) -> None:
        t0 = time.perf_counter()
        # Fewer rows per transaction: each task brings its steps.
        size = max(1, self.batch_size // 4)
        with self._bar(len(rows), f"{dataset.value}: tasks") as bar:
            for batch in batches(rows, size):
                self._write(cypher.CREATE_TASKS[dataset], list(batch))
                bar.update(len(batch))
        self.timings["load"] += time.perf_counter() - t0

    def derive_next(self, dataset: Dataset) -> NextCounts:
        """Recompute NEXT (event and concept level) and frequencies from all STEP of the dataset."""
        t0 = time.perf_counter()
        sequences: dict[str, list[StepRow]] = defaultdict(list)
        for r in self._read(cypher.STEP_SEQUENCES[dataset]):
            sequences[r["task"]].append((r["i"], r["event"], r["concept"]))
        counts = count_transitions(dataset, sequences.values())

        run_autocommit(self.driver, self.database, cypher.DELETE_EVENT_NEXT[dataset])
        run_autocommit(self.driver, self.database, cypher.DELETE_CONCEPT_NEXT, dataset=dataset.value)
        self._write_rows(cypher.CREATE_EVENT_NEXT, counts.event_next_rows(), f"{dataset.value}: event NEXT")
        self._write_rows(cypher.CREATE_CONCEPT_NEXT, counts.concept_next_rows(), f"{dataset.value}: concept NEXT")
        for batch in batches(sorted(counts.event_freq.items()), self.batch_size * 5):
            self._write(cypher.SET_EVENT_FREQUENCY, [{"uid": u, "n": n} for u, n in batch])
        for batch in batches(counts.concept_rows(), self.batch_size * 5):
            self._write(cypher.SET_CONCEPT_COUNTS, list(batch))
        self.run(cypher.DELETE_ORPHAN_CONCEPTS, dataset=dataset.value)
        self.timings["load"] += time.perf_counter() - t0
        return NextCounts(len(counts.event_next), len(counts.concept_next))

    def fill_step_ends(self, dataset: Dataset, split: str, tasks: dict[str, list[list[str] | None]]) -> int:
        """Give the steps of tasks written before steps carried end objects theirs (`tasks`: uid -> the
        end objects of each step); returns how many tasks had steps without them."""
        lacking = [r["uid"] for r in self._read(cypher.TASKS_WITHOUT_STEP_ENDS, dataset=dataset.value, split=split)]
        rows = [{"uid": uid, "ends": tasks[uid]} for uid in sorted(lacking) if uid in tasks]
        t0 = time.perf_counter()
        self._write_rows(cypher.SET_STEP_ENDS, rows, f"{dataset.value}: step end objects")
        self.timings["load"] += time.perf_counter() - t0
        return len(rows)

    def derive_ends(self, dataset: Dataset) -> int:
        """Recompute ENDS_NEAR and the durations of the dataset's events and concepts from all its STEP;
        returns the ENDS_NEAR relationships written."""
        t0 = time.perf_counter()
        steps = [StepEnd(r["event"], r["concept"], r["n_actions"],
                         tuple(r["end_objects"]) if r["end_objects"] is not None else None)
                 for r in self._read(cypher.STEP_ENDS[dataset])]
        ends = count_ends(dataset, steps)
        run_autocommit(self.driver, self.database, cypher.DELETE_EVENT_ENDS[dataset])
        run_autocommit(self.driver, self.database, cypher.DELETE_CONCEPT_ENDS, dataset=dataset.value)
        for batch in batches(ends.names(), self.batch_size * 5):
            self.run(cypher.MERGE_OBJECT_CLASSES, names=list(batch))
        event_ends, concept_ends = ends.event_end_rows(), ends.concept_end_rows()
        self._write_rows(cypher.CREATE_EVENT_ENDS, event_ends, f"{dataset.value}: event ENDS_NEAR")
        self._write_rows(cypher.CREATE_CONCEPT_ENDS, concept_ends, f"{dataset.value}: concept ENDS_NEAR")
        self._write_rows(cypher.SET_EVENT_END_STATS, ends.event_rows(), f"{dataset.value}: event durations")
        self._write_rows(cypher.SET_CONCEPT_END_STATS, ends.concept_rows(), f"{dataset.value}: concept durations")
        self.run(cypher.DELETE_ORPHAN_OBJECT_CLASSES)
        self.timings["load"] += time.perf_counter() - t0
        return len(event_ends) + len(concept_ends)

    def _write_rows(self, query: str, rows: list[dict], desc: str) -> None:
        with self._bar(len(rows), desc) as bar:
            for batch in batches(rows, self.batch_size * 5):
                self._write(query, list(batch))
                bar.update(len(batch))

