"""The grown graph of `eventkg bench scale`: the real graph read back, and synthetic copies of it that
keep its distribution, written as neo4j-admin import files.

A factor f adds f - 1 synthetic copies. Copy c holds, for each real event, one synthetic event of the
same dataset and concept whose text recombines the event's text with another event's of that concept
(the head of one, the tail of the other, so it reads like a subtask) and whose vector is the event's
moved towards that partner's and by a little noise, re-normalised: the model is never run, yet the
vectors stay where the real ones live. The copy repeats the real NEXT structure between its own events
(same counts and probabilities) and holds a synthetic task for each real task, stepping through the
copy's events in the task's order. Concepts are the real ones (a synthetic event IS_A its source's).
Every synthetic node carries the label `Synthetic`, `synthetic: true` and `synthetic_of` (the uid of
the real node it was made from). The same source, factor and seed give the same files.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, LiteralString

import neo4j
import numpy as np

from kg_schema.graph import event_label, event_uid, task_label, task_uid
from services.ingest.bulk_import import (
    ARRAY_DELIMITER,
    CONCEPT_HEADER,
    CONCEPT_NEXT_HEADER,
    EVENT_HEADER,
    EVENT_NEXT_HEADER,
    IS_A_HEADER,
    STEP_HEADER,
    TASK_HEADER,
    CsvFile,
    ImportFiles,
    csv_number,
    csv_strings,
    csv_text,
    vector_writer,
)
from services.ingest.normalize import normalise_text

SYNTHETIC_LABEL = "Synthetic"
MARK_HEADER = ["synthetic:boolean", "synthetic_of"]

# How far a synthetic vector moves towards its text partner's (uniform in this range), and the norm of
# the isotropic noise added before re-normalising (spread over every dimension).
PARTNER_WEIGHT = (0.15, 0.45)
NOISE_NORM = 0.15
TEXT_ATTEMPTS = 8  # recombinations tried before a synthetic text falls back to a numbered one

SOURCE_EVENTS: LiteralString = """
MATCH (e:Event) WHERE e.embedding IS NOT NULL AND NOT e:Synthetic
OPTIONAL MATCH (e)-[:IS_A]->(c:Concept)
RETURN e.uid AS uid, e.dataset AS dataset, e.norm AS norm, e.text AS text, e.concept AS concept,
       e.action AS action, e.args AS args, e.embedding AS embedding, e.frequency AS frequency,
       c.uid AS concept_uid
ORDER BY uid
"""
SOURCE_CONCEPTS: LiteralString = """
MATCH (c:Concept)
RETURN c.uid AS uid, c.dataset AS dataset, c.key AS key, c.action AS action, c.n_events AS n_events,
       c.frequency AS frequency
ORDER BY uid
"""
SOURCE_TASKS: LiteralString = """
MATCH (t:Task) WHERE t.embedding IS NOT NULL AND NOT t:Synthetic
CALL (t) {
  MATCH (t)-[s:STEP]->(e:Event)
  WITH s, e ORDER BY s.i
  RETURN collect({i: s.i, event: e.uid, text: s.text, n_actions: s.n_actions, action: s.action,
                  args: s.args, end_objects: s.end_objects}) AS steps
}
RETURN t.uid AS uid, t.dataset AS dataset, t.split AS split, t.source_id AS source_id, t.text AS text,
       t.scan AS scan, t.task_type AS task_type, t.scene AS scene, t.n_steps AS n_steps,
       t.embedding AS embedding, steps
ORDER BY uid
"""
SOURCE_EVENT_NEXT: LiteralString = """
MATCH (a:Event)-[r:NEXT]->(b:Event) WHERE NOT a:Synthetic AND NOT b:Synthetic
RETURN a.uid AS a, b.uid AS b, r.count AS count, r.probability AS probability ORDER BY a, b
"""
SOURCE_CONCEPT_NEXT: LiteralString = """
MATCH (a:Concept)-[r:NEXT]->(b:Concept)
RETURN a.uid AS a, b.uid AS b, r.count AS count, r.probability AS probability ORDER BY a, b
"""
SOURCE_LOADS: LiteralString = "MATCH (l:Load) RETURN properties(l) AS props ORDER BY l.uid"
COPY_LOAD: LiteralString = "CREATE (l:Load) SET l = $props"


@dataclass
class SourceGraph:
    """The real graph, as read back: rows in uid order, embeddings as float32 matrices."""

    events: list[dict[str, Any]]
    event_vectors: np.ndarray
    concepts: list[dict[str, Any]]
    tasks: list[dict[str, Any]]
    task_vectors: np.ndarray
    event_next: list[dict[str, Any]]
    concept_next: list[dict[str, Any]]
    loads: list[dict[str, Any]] = field(default_factory=list)

    @property
    def dimension(self) -> int:
        return int(self.event_vectors.shape[1])


def _rows(driver: neo4j.Driver, database: str, query: LiteralString) -> Iterator[dict[str, Any]]:
    with driver.session(database=database, default_access_mode=neo4j.READ_ACCESS, fetch_size=5000) as session:
        for record in session.run(query):
            yield record.data()


def _with_vectors(rows: Iterator[dict[str, Any]]) -> tuple[list[dict[str, Any]], np.ndarray]:
    """The rows without their embedding, and the embeddings as unit float32 rows: each is converted
    as it arrives (a list of Python floats takes eight times the memory)."""
    out, vectors = [], []
    for row in rows:
        vectors.append(np.asarray(row.pop("embedding"), dtype=np.float32))
        out.append(row)
    matrix = np.vstack(vectors) if vectors else np.zeros((0, 0), dtype=np.float32)
    return out, matrix / np.maximum(np.linalg.norm(matrix, axis=1, keepdims=True), 1e-12)


def read_source(driver: neo4j.Driver, database: str) -> SourceGraph:
    events, event_vectors = _with_vectors(_rows(driver, database, SOURCE_EVENTS))
    if not events:
        raise RuntimeError("the graph has no event with an embedding: build it first (`eventkg ingest`)")
    tasks, task_vectors = _with_vectors(_rows(driver, database, SOURCE_TASKS))
    return SourceGraph(events, event_vectors, list(_rows(driver, database, SOURCE_CONCEPTS)), tasks, task_vectors,
                       list(_rows(driver, database, SOURCE_EVENT_NEXT)),
                       list(_rows(driver, database, SOURCE_CONCEPT_NEXT)),
                       [r["props"] for r in _rows(driver, database, SOURCE_LOADS)])


def copy_loads(driver: neo4j.Driver, database: str, source: SourceGraph) -> None:
    """The real graph's provenance into the grown one (the service checks the embedding model by it)."""
    for props in source.loads:
        driver.execute_query(COPY_LOAD, {"props": props}, database_=database)


# --- the synthetic copies ------------------------------------------------------------------------------

def _partners(groups: list[np.ndarray], n: int, rng: np.random.Generator) -> np.ndarray:
    """For each row another row of its group (itself in a group of one)."""
    out = np.arange(n)
    for members in groups:
        if len(members) > 1:
            shift = rng.integers(1, len(members), size=len(members))
            out[members] = members[(np.arange(len(members)) + shift) % len(members)]
    return out


def _groups(keys: list[Any]) -> list[np.ndarray]:
    by_key: dict[Any, list[int]] = defaultdict(list)
    for i, key in enumerate(keys):
        by_key[key].append(i)
    return [np.asarray(rows) for _, rows in sorted(by_key.items(), key=lambda kv: str(kv[0]))]


def _moved(vectors: np.ndarray, partners: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    n, d = vectors.shape
    weight = rng.uniform(*PARTNER_WEIGHT, size=(n, 1)).astype(np.float32)
    noise = rng.normal(0.0, NOISE_NORM / np.sqrt(d), size=(n, d)).astype(np.float32)
    moved = (1 - weight) * vectors + weight * vectors[partners] + noise
    return moved / np.linalg.norm(moved, axis=1, keepdims=True)


def _recombined(head: str, tail: str, rng: np.random.Generator) -> str:
    a, b = head.split(), tail.split()
    cut_a = int(rng.integers(1, len(a))) if len(a) > 1 else 1
    cut_b = int(rng.integers(1, len(b))) if len(b) > 1 else 0
    return " ".join(a[:cut_a] + b[cut_b:])


@dataclass
class CopyStats:
    events: int = 0
    tasks: int = 0
    numbered_texts: int = 0  # recombinations that all collided with an existing text


class Grower:
    """The synthetic copies of one source graph, for a seed; copy c is the same whatever the factor."""

    def __init__(self, source: SourceGraph, seed: int) -> None:
        self.source = source
        self.seed = seed
        self._event_groups = _groups([(e["dataset"], e["concept_uid"]) for e in source.events])
        self._task_groups = _groups([(t["dataset"], t["task_type"]) for t in source.tasks])
        # Normalised texts taken per dataset (events are unique per dataset on them), across copies.
        self._taken: dict[str, set[str]] = defaultdict(set)
        for e in source.events:
            self._taken[e["dataset"]].add(e["norm"] or normalise_text(e["text"]))
        self.stats = CopyStats()

    def events(self, copy: int) -> tuple[list[dict[str, Any]], np.ndarray]:
        """Copy `copy` (1-based) of every real event, in the source's order, with its vectors."""
        rng = np.random.default_rng([self.seed, copy, 0])
        src = self.source.events
        partners = _partners(self._event_groups, len(src), rng)
        vectors = _moved(self.source.event_vectors, partners, rng)
        out = []
        for i, event in enumerate(src):
            text = self._text(event, src[int(partners[i])]["text"], copy, i, rng)
            norm = normalise_text(text)
            out.append({**event, "uid": event_uid(event["dataset"], norm), "norm": norm, "text": text,
                        "synthetic_of": event["uid"]})
        self.stats.events += len(out)
        return out, vectors

    def _text(self, event: dict[str, Any], partner: str, copy: int, i: int, rng: np.random.Generator) -> str:
        taken = self._taken[event["dataset"]]
        for attempt in range(TEXT_ATTEMPTS):
            text = _recombined(event["text"], partner if attempt % 2 == 0 else event["text"], rng)
            norm = normalise_text(text)
            if norm and norm not in taken:
                taken.add(norm)
                return text
        self.stats.numbered_texts += 1
        text = f"{event['text']} ({copy}.{i})"
        taken.add(normalise_text(text))
        return text

    def tasks(self, copy: int, events: dict[str, dict[str, Any]]) -> tuple[list[dict[str, Any]], np.ndarray]:
        """Copy `copy` of every real task, stepping through the copy's events (`events`: real uid ->
        its synthetic event) with their texts, in the source's order, with its vectors."""
        rng = np.random.default_rng([self.seed, copy, 1])
        src = self.source.tasks
        partners = _partners(self._task_groups, len(src), rng)
        vectors = _moved(self.source.task_vectors, partners, rng)
        out = []
        for i, task in enumerate(src):
            source_id = f"synthetic-{copy}/{task['source_id']}"
            steps = [{**s, "event": events[s["event"]]["uid"], "text": events[s["event"]]["text"]}
                     for s in task["steps"]]
            out.append({**task, "uid": task_uid(task["dataset"], task["split"], source_id), "source_id": source_id,
                        "text": _recombined(task["text"], src[int(partners[i])]["text"], rng), "steps": steps,
                        "synthetic_of": task["uid"]})
        self.stats.tasks += len(out)
        return out, vectors


# --- import files ----------------------------------------------------------------------------------------

class ImportWriter:
    """The grown graph's neo4j-admin import files: the real rows, then each synthetic copy's."""

    def __init__(self, folder: Path, dimension: int) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        self.vector = vector_writer(dimension)
        self.files = {name: CsvFile(folder / f"{name}.csv", header) for name, header in [
            ("events", EVENT_HEADER + MARK_HEADER), ("concepts", CONCEPT_HEADER), ("tasks", TASK_HEADER + MARK_HEADER),
            ("is_a", IS_A_HEADER), ("step", STEP_HEADER), ("event_next", EVENT_NEXT_HEADER),
            ("concept_next", CONCEPT_NEXT_HEADER)]}

    def close(self) -> ImportFiles:
        for f in self.files.values():
            f.close()
        return ImportFiles([self.files[n].path for n in ("events", "concepts", "tasks")],
                           [self.files[n].path for n in ("is_a", "step", "event_next", "concept_next")], {})

    @staticmethod
    def _mark(row: dict[str, Any]) -> list[str]:
        of = row.get("synthetic_of")
        return ["true", csv_text(of)] if of is not None else ["", ""]

    @staticmethod
    def _labels(base: str, dataset_label: str, synthetic: bool) -> str:
        return csv_text(ARRAY_DELIMITER.join([base, dataset_label, *([SYNTHETIC_LABEL] if synthetic else [])]))

    def events(self, rows: list[dict[str, Any]], vectors: np.ndarray) -> None:
        for e, v in zip(rows, vectors, strict=True):
            self.files["events"].write([
                csv_text(e["uid"]), self._labels("Event", event_label(e["dataset"]), "synthetic_of" in e),
                csv_text(e["dataset"]), csv_text(e["norm"]), csv_text(e["text"]), csv_text(e["concept"]),
                csv_text(e["action"]), csv_strings(e["args"], f"event {e['uid']}"), self.vector(v),
                csv_number(e["frequency"]), *self._mark(e)])
            if e["concept_uid"] is not None:
                self.files["is_a"].write([csv_text(e["uid"]), csv_text(e["concept_uid"]), "IS_A"])

    def tasks(self, rows: list[dict[str, Any]], vectors: np.ndarray) -> None:
        for t, v in zip(rows, vectors, strict=True):
            self.files["tasks"].write([
                csv_text(t["uid"]), self._labels("Task", task_label(t["dataset"]), "synthetic_of" in t),
                csv_text(t["dataset"]), csv_text(t["split"]), csv_text(t["source_id"]), csv_text(t["text"]),
                csv_text(t["scan"]), csv_text(t["task_type"]), csv_text(t["scene"]), csv_number(t["n_steps"]),
                self.vector(v), *self._mark(t)])
            for s in t["steps"]:
                self.files["step"].write([
                    csv_text(t["uid"]), csv_text(s["event"]), "STEP", csv_number(s["i"]), csv_text(s["text"]),
                    csv_number(s["n_actions"]), csv_text(s["action"]),
                    csv_strings(s["args"], f"step {s['i']} of task {t['uid']}"),
                    csv_strings(s.get("end_objects"), f"end objects of step {s['i']} of task {t['uid']}")])

    def next_rows(self, name: str, rows: list[dict[str, Any]], uids: dict[str, str] | None = None) -> None:
        for r in rows:
            a, b = (r["a"], r["b"]) if uids is None else (uids[r["a"]], uids[r["b"]])
            self.files[name].write([csv_text(a), csv_text(b), "NEXT", csv_number(r["count"]),
                                    csv_number(r["probability"])])

    def concepts(self, rows: list[dict[str, Any]]) -> None:
        for c in rows:
            self.files["concepts"].write([csv_text(c["uid"]), csv_text("Concept"), csv_text(c["dataset"]),
                                          csv_text(c["key"]), csv_text(c["action"]), csv_number(c["n_events"]),
                                          csv_number(c["frequency"])])


@dataclass
class GrownGraph:
    """What was written: the import files, every event's uid, text and vector (the exact search's
    truth), and the counts."""

    files: ImportFiles
    uids: list[str]
    texts: list[str]
    vectors: np.ndarray
    counts: dict[str, int]


def write_grown(folder: Path, source: SourceGraph, factor: int, seed: int) -> GrownGraph:
    """The import files of the source graph grown to `factor` times its events and tasks."""
    if factor < 1:
        raise ValueError(f"a factor is a whole number >= 1, got {factor}")
    grower = Grower(source, seed)
    writer = ImportWriter(folder, source.dimension)
    n = len(source.events)
    vectors = np.empty((n * factor, source.dimension), dtype=np.float32)
    vectors[:n] = source.event_vectors
    uids, texts = [e["uid"] for e in source.events], [e["text"] for e in source.events]
    try:
        writer.concepts(source.concepts)
        writer.next_rows("concept_next", source.concept_next)
        writer.events(source.events, source.event_vectors)
        writer.tasks(source.tasks, source.task_vectors)
        writer.next_rows("event_next", source.event_next)
        for copy in range(1, factor):
            events, event_vectors = grower.events(copy)
            writer.events(events, event_vectors)
            vectors[copy * n:(copy + 1) * n] = event_vectors
            uids += [e["uid"] for e in events]
            texts += [e["text"] for e in events]
            by_source = {e["synthetic_of"]: e for e in events}
            writer.tasks(*grower.tasks(copy, by_source))
            writer.next_rows("event_next", source.event_next, {real: e["uid"] for real, e in by_source.items()})
    finally:
        files = writer.close()
    counts = {"events": n * factor, "tasks": len(source.tasks) * factor, "synthetic_events": grower.stats.events,
              "synthetic_tasks": grower.stats.tasks, "numbered_texts": grower.stats.numbered_texts,
              "event_next": len(source.event_next) * factor}
    return GrownGraph(files, uids, texts, vectors, counts)


def neighbour_cosines(vectors: np.ndarray, sample: np.ndarray, chunk: int = 64) -> np.ndarray:
    """The cosine of each sampled row's nearest other row: how dense the neighbourhoods are."""
    out = np.empty(len(sample), dtype=np.float32)
    for start in range(0, len(sample), chunk):
        rows = sample[start:start + chunk]
        scores = vectors[rows] @ vectors.T
        scores[np.arange(len(rows)), rows] = -np.inf
        out[start:start + len(rows)] = scores.max(axis=1)
    return out


def neighbourhoods(grown: GrownGraph, real_events: int, seed: int, n: int = 500) -> dict[str, dict[str, float]]:
    """Nearest-neighbour cosines (quartiles) of sampled real events among the real ones and in the grown
    graph, and of sampled synthetic events in the grown graph: whether the copies keep the real
    neighbourhoods (a synthetic event as near its neighbours as a real one is to its own)."""
    rng = np.random.default_rng([seed, 2])
    real = rng.choice(real_events, size=min(n, real_events), replace=False)

    def quartiles(values: np.ndarray) -> dict[str, float]:
        return {name: round(float(np.percentile(values, q)), 4) for name, q in (("p25", 25), ("p50", 50), ("p75", 75))}

    out = {"real_among_real": quartiles(neighbour_cosines(grown.vectors[:real_events], real))}
    if len(grown.vectors) > real_events:
        synthetic = rng.choice(np.arange(real_events, len(grown.vectors)), size=min(n, real_events), replace=False)
        out["real_in_grown"] = quartiles(neighbour_cosines(grown.vectors, real))
        out["synthetic_in_grown"] = quartiles(neighbour_cosines(grown.vectors, synthetic))
    return out
