"""From-scratch builds with `neo4j-admin database import full`, for the locally managed server.

Why: on this kind of machine transactional Cypher writes stay at a few thousand nodes and
relationships per second (each event carries a 384-float embedding, and every write updates two
HNSW vector indexes); the offline importer writes the same graph an order of magnitude faster and
the vector indexes are then populated in one pass. It replaces the database, so the pipeline uses it
only when the database holds no events or tasks.

Crash safety: a marker file in the server's run folder is written before the server is stopped and
removed only once the imported graph is migrated and its provenance written. A re-run that finds
the marker imports again from the same input, so a killed build converges to the same graph.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kg_schema.errors import BadInput
from kg_schema.graph import Dataset, event_label, task_label
from services.ingest.graph_build import GraphRows
from services.ingest.progress import QUIET, BuildProgress
from services.ingest.transitions import NextCounts, Transitions, count_transitions
from services.neo4j_local.server import LocalNeo4j, LocalServerError

ARRAY_DELIMITER = "\x1f"  # never in the datasets' text; checked for every array value
MARKER = "eventkg-import.json"


@dataclass
class DatasetImport:
    """One dataset's rows with their embeddings (rows of `event_vectors` follow `rows.events`)."""

    dataset: Dataset
    rows: GraphRows
    event_vectors: np.ndarray
    task_vectors: np.ndarray

    def transitions(self) -> Transitions:
        sequences = ([(s["i"], s["event_uid"], self.rows.events[s["event_uid"]].concept) for s in t.steps]
                     for t in self.rows.tasks)
        return count_transitions(self.dataset, sequences)


def marker_path(server: LocalNeo4j) -> Path:
    return server.home / "run" / MARKER


def interrupted(server: LocalNeo4j) -> bool:
    """True when an earlier import did not finish (its marker is still there)."""
    return marker_path(server).exists()


# --- CSV ---

def csv_text(value: str | None) -> str:
    return "" if value is None else '"' + value.replace('"', '""') + '"'


def csv_number(value: int | float | None) -> str:
    return "" if value is None else repr(value)


def csv_strings(values: Sequence[str] | None, where: str) -> str:
    if not values:  # an empty array imports as no property (a quoted "" would be [""])
        return ""
    for v in values:
        if ARRAY_DELIMITER in v:
            raise BadInput(f"{where}: array value {v!r} contains the import's array delimiter U+001F")
    return csv_text(ARRAY_DELIMITER.join(values))


def vector_writer(dimension: int) -> Callable[[np.ndarray], str]:
    # 9 significant digits round-trip a float32 exactly.
    template = ARRAY_DELIMITER.join(["%.9g"] * dimension)
    return lambda v: template % tuple(v.tolist())


class CsvFile:
    def __init__(self, path: Path, header: list[str]) -> None:
        self.path = path
        self._f = path.open("w", encoding="utf-8", newline="")
        self._f.write(",".join(header) + "\n")
        self.rows = 0

    def write(self, fields: Iterable[str]) -> None:
        self._f.write(",".join(fields) + "\n")
        self.rows += 1

    def close(self) -> None:
        self._f.close()


EVENT_HEADER = ["uid:ID(Event)", ":LABEL", "dataset", "norm", "text", "concept", "action", "args:string[]",
                "embedding:float[]", "frequency:long"]
CONCEPT_HEADER = ["uid:ID(Concept)", ":LABEL", "dataset", "key", "action", "n_events:long", "frequency:long"]
TASK_HEADER = ["uid:ID(Task)", ":LABEL", "dataset", "split", "source_id", "text", "scan", "task_type",
               "scene", "n_steps:long", "embedding:float[]"]
IS_A_HEADER = [":START_ID(Event)", ":END_ID(Concept)", ":TYPE"]
# An empty end_objects field imports as no property: the build's Cypher step then sets the empty lists.
STEP_HEADER = [":START_ID(Task)", ":END_ID(Event)", ":TYPE", "i:long", "text", "n_actions:long", "action",
               "args:string[]", "end_objects:string[]"]
EVENT_NEXT_HEADER = [":START_ID(Event)", ":END_ID(Event)", ":TYPE", "count:long", "probability:double"]
CONCEPT_NEXT_HEADER = [":START_ID(Concept)", ":END_ID(Concept)", ":TYPE", "count:long", "probability:double"]


@dataclass
class ImportFiles:
    nodes: list[Path]
    relationships: list[Path]
    counts: dict[str, NextCounts]  # by dataset


def write_import_files(folder: Path, parts: list[DatasetImport], progress: BuildProgress = QUIET) -> ImportFiles:
    """The CSV files of the whole graph (all datasets), headers included."""
    folder.mkdir(parents=True, exist_ok=True)
    files = {name: CsvFile(folder / f"{name}.csv", header) for name, header in [
        ("events", EVENT_HEADER), ("concepts", CONCEPT_HEADER), ("tasks", TASK_HEADER), ("is_a", IS_A_HEADER),
        ("step", STEP_HEADER), ("event_next", EVENT_NEXT_HEADER), ("concept_next", CONCEPT_NEXT_HEADER)]}
    counts: dict[str, NextCounts] = {}
    try:
        for part in parts:
            counts[part.dataset.value] = _write_dataset(files, part, progress)
    finally:
        for f in files.values():
            f.close()
    node_files = [files[n].path for n in ("events", "concepts", "tasks")]
    rel_files = [files[n].path for n in ("is_a", "step", "event_next", "concept_next")]
    return ImportFiles(node_files, rel_files, counts)


def _write_dataset(files: dict[str, CsvFile], part: DatasetImport, progress: BuildProgress) -> NextCounts:
    rows, d = part.rows, part.dataset.value
    transitions = part.transitions()
    vector = vector_writer(part.event_vectors.shape[1] if len(part.event_vectors) else 0)
    labels = {"event": csv_text(f"Event{ARRAY_DELIMITER}{event_label(d)}"),
              "task": csv_text(f"Task{ARRAY_DELIMITER}{task_label(d)}")}
    bar = progress.bar(len(rows.events) + len(rows.tasks), f"{d}: events and tasks into import files", unit="row")
    for event, v in zip(rows.events.values(), part.event_vectors, strict=True):
        files["events"].write([
            csv_text(event.uid), labels["event"], csv_text(d), csv_text(event.norm), csv_text(event.text),
            csv_text(event.concept), csv_text(event.action), csv_strings(event.args, f"event {event.uid}"), vector(v),
            csv_number(transitions.event_freq.get(event.uid)),
        ])
        files["is_a"].write([csv_text(event.uid), csv_text(event.concept_uid), "IS_A"])
        bar.update(1)
    concept_counts = {r["uid"]: r for r in transitions.concept_rows()}
    for concept in rows.concepts.values():
        c = concept_counts.get(concept.uid, {})
        files["concepts"].write([csv_text(concept.uid), csv_text("Concept"), csv_text(d), csv_text(concept.key),
                                 csv_text(concept.action), csv_number(c.get("events")), csv_number(c.get("n"))])
    task_vector = vector_writer(part.task_vectors.shape[1] if len(part.task_vectors) else 0)
    for task, v in zip(rows.tasks, part.task_vectors, strict=True):
        p = task.props()
        files["tasks"].write([csv_text(task.uid), labels["task"], csv_text(d), csv_text(p["split"]),
                              csv_text(p["source_id"]), csv_text(p["text"]), csv_text(p["scan"]),
                              csv_text(p["task_type"]), csv_text(p["scene"]), csv_number(p["n_steps"]),
                              task_vector(v)])
        for s in task.steps:
            files["step"].write([csv_text(task.uid), csv_text(s["event_uid"]), "STEP", csv_number(s["i"]),
                                 csv_text(s["text"]), csv_number(s["n_actions"]), csv_text(s["action"]),
                                 csv_strings(s["args"], f"step {s['i']} of task {task.uid}"),
                                 csv_strings(s["end_objects"], f"end objects of step {s['i']} of task {task.uid}")])
        bar.update(1)
    bar.close()
    event_next, concept_next = transitions.event_next_rows(), transitions.concept_next_rows()
    for name, next_rows in (("event_next", event_next), ("concept_next", concept_next)):
        for r in next_rows:
            files[name].write([csv_text(r["a"]), csv_text(r["b"]), "NEXT", csv_number(r["count"]),
                               csv_number(r["probability"])])
    return NextCounts(len(event_next), len(concept_next))


# --- running the importer ---

def run_import(server: LocalNeo4j, database: str, files: ImportFiles, info: dict[str, Any],
               log: Path, start_timeout: float = 180.0) -> dict[str, float]:
    """Stops the server, replaces `database` with the files' graph, starts it again.

    Returns the seconds of each step (server_stop, import_tool, server_start). Leaves the marker in
    place: the caller removes it (`finish`) once the graph is migrated.
    """
    marker_path(server).parent.mkdir(parents=True, exist_ok=True)
    marker_path(server).write_text(json.dumps(info), encoding="utf-8")
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    server.stop()
    seconds["server_stop"] = time.perf_counter() - t0
    args = ["database", "import", "full", database, "--overwrite-destination=true",
            f"--array-delimiter=U+{ord(ARRAY_DELIMITER):04X}", "--multiline-fields=true",
            f"--report-file={log.with_suffix('.report')}"]
    args += [f"--nodes={p}" for p in files.nodes] + [f"--relationships={p}" for p in files.relationships]
    t0 = time.perf_counter()
    with log.open("w", encoding="utf-8") as out:
        try:
            server.admin(*args, heap="1g", what="neo4j-admin import", stdout=out.fileno())
        except LocalServerError as exc:
            tail = "\n".join(log.read_text(errors="replace").splitlines()[-15:])
            raise LocalServerError(f"{exc}; the import log {log} ends:\n{tail}") from exc
    seconds["import_tool"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    server.start(timeout=start_timeout)
    seconds["server_start"] = time.perf_counter() - t0
    return seconds


def finish(server: LocalNeo4j, folder: Path) -> None:
    marker_path(server).unlink(missing_ok=True)
    shutil.rmtree(folder, ignore_errors=True)
