"""The ingest pipeline: read + extract -> conceptualise -> embed -> load, per dataset, with provenance."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import neo4j
import numpy as np

from kg_schema import cypher
from kg_schema.db import reset_bookmarks
from kg_schema.embedding import Encode, encode_all, make_encoder, model_dimension
from kg_schema.errors import BadInput
from kg_schema.graph import Dataset
from kg_schema.instructions import Extractor
from kg_schema.migrations import Migrator
from kg_schema.paths import MIGRATIONS_DIR
from kg_schema.settings import EmbeddingConfig
from services.ingest import bulk_import
from services.ingest.graph_build import GraphRows, build_rows
from services.ingest.load import Loader
from services.ingest.progress import BuildProgress
from services.ingest.readers import read_dataset
from services.neo4j_local.server import LocalNeo4j

Method = Literal["auto", "cypher", "import"]
# The load phase of an import build, in order.
IMPORT_PHASES = ("import_files", "server_stop", "import_tool", "server_start", "index", "ends")


@dataclass
class DatasetSummary:
    dataset: str
    split: str
    files: int = 0
    records: int = 0
    tasks_read: int = 0
    tasks_written: int = 0
    events: int = 0
    events_embedded: int = 0
    concepts: int = 0
    subtasks: int = 0
    event_next: int = 0
    concept_next: int = 0
    ends_near: int = 0
    skipped: list[str] = field(default_factory=list)
    adjusted: dict[str, int] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def written(self) -> int:
        """Nodes + relationships this load wrote (events, concepts, tasks; IS_A, STEP, NEXT)."""
        steps = self.subtasks if self.tasks_written == self.tasks_read else 0
        return (self.events + self.concepts + self.tasks_written + self.events + steps
                + self.event_next + self.concept_next + self.ends_near)

    @property
    def load_rate(self) -> float:
        return self.written / self.seconds["load"] if self.seconds.get("load") else 0.0

    def counts(self) -> dict[str, Any]:
        out = {k: v for k, v in self.__dict__.items() if k not in ("skipped", "dataset", "split")}
        out["skipped"] = len(self.skipped)
        return out


@dataclass
class BuildReport:
    """What one `ingest` call did: per-dataset summaries, how it loaded, the phase times of the whole."""

    method: str  # cypher | import
    datasets: list[DatasetSummary]
    seconds: dict[str, float] = field(default_factory=dict)  # read_extract, embed, load, (import phases), total
    texts_encoded: int = 0  # distinct texts the model ran for (a repeated text is embedded once per build)

    @property
    def written(self) -> int:
        return sum(s.written for s in self.datasets)

    @property
    def load_rate(self) -> float:
        return self.written / self.seconds["load"] if self.seconds.get("load") else 0.0


def ingest(driver: neo4j.Driver, database: str, data_dir: Path, datasets: list[Dataset], split: str,
           emb: EmbeddingConfig, limit: int | None = None, progress: bool = True,
           batch_size: int = 2000, extractor: Extractor | None = None, method: Method = "cypher",
           server: LocalNeo4j | None = None) -> BuildReport:
    """Load each dataset's split; `extractor` splits R2R/REVERIE paragraphs (default rule-based).

    method: 'cypher' writes in UNWIND transactions (adds to any graph); 'import' replaces the
    database of the locally managed `server` with neo4j-admin import (from-scratch builds only);
    'auto' imports when it can (a local server and no events or tasks yet), else cypher.
    """
    started = time.perf_counter()
    shown = BuildProgress(progress)
    dimension = model_dimension(emb.embedding_model, emb.embedding_device)
    if _use_import(method, driver, database, server):
        assert server is not None
        shown.phase(f"building {', '.join(d.value for d in datasets)}/{split} by neo4j-admin import")
        report = _build_by_import(driver, database, server, data_dir, datasets, split, emb, limit, shown,
                                  extractor, dimension)
    else:
        shown.phase(f"building {', '.join(d.value for d in datasets)}/{split} by Cypher transactions")
        Migrator(driver, database, MIGRATIONS_DIR, dimension).migrate()
        loader = Loader(driver, database, batch_size=batch_size, progress=shown)
        embed = BuildEmbeddings(emb, shown, dimension)
        summaries = [_ingest_one(loader, data_dir, d, split, emb, limit, shown, extractor, embed) for d in datasets]
        report = BuildReport("cypher", summaries, {
            k: round(sum(s.seconds.get(k, 0.0) for s in summaries), 2) for k in ("read_extract", "embed", "load")},
            texts_encoded=embed.encoded)
    report.seconds["total"] = round(time.perf_counter() - started, 2)
    return report


def _use_import(method: Method, driver: neo4j.Driver, database: str, server: LocalNeo4j | None) -> bool:
    if method == "cypher":
        return False
    if server is None:
        if method == "import":
            raise BadInput("--method import needs the locally managed Neo4j (`eventkg neo4j start`, the "
                           "configured EVENTKG_NEO4J_URI pointing at it): neo4j-admin writes its files directly")
        return False
    if bulk_import.interrupted(server):
        return True  # an earlier import was cut short: redo it, whatever the database holds now
    if database != "neo4j":
        if method == "import":
            raise BadInput(f"--method import builds the default database 'neo4j', not {database!r}")
        return False
    held = driver.execute_query(cypher.GRAPH_NODES, database_=database, routing_=neo4j.RoutingControl.READ)
    n = held.records[0]["n"]
    if n and method == "import":
        raise BadInput(f"the database already holds {n:,} events and tasks, and an import replaces the "
                       "database: use --method cypher to add to it, or start from an empty database")
    return n == 0


@lru_cache(maxsize=2)
def _encoder(model: str, device: str, backend: str, batch_size: int, precision: str) -> Encode:
    # Every core (threads 0): a build has the machine to itself, unlike the service's one query thread.
    return make_encoder(model, device, backend, threads=0, batch_size=batch_size, precision=precision)


class BuildEmbeddings:
    """The vectors of every text embedded so far in one build: a text that repeats (tasks sharing a
    coarse instruction, an event's text that is also a task's, R2R and REVERIE instructions in both
    datasets) is embedded once. Over the full train build: 173,122 distinct texts of 193,064, where
    embedding per dataset and per kind embedded 184,798."""

    def __init__(self, emb: EmbeddingConfig, progress: BuildProgress, dimension: int) -> None:
        self.emb = emb
        self.progress = progress
        self.dimension = dimension
        self._known: dict[str, np.ndarray] = {}

    @property
    def encoded(self) -> int:
        """How many texts the model has run for so far."""
        return len(self._known)

    def __call__(self, texts: list[str], what: str) -> np.ndarray:
        """One row per text."""
        distinct = list(dict.fromkeys(texts))
        new = [t for t in distinct if t not in self._known]
        self.progress.phase(f"{what}: {len(new):,} texts to embed ({len(distinct) - len(new):,} more distinct "
                            "ones embedded already)")
        if new:
            with self.progress.bar(len(new), what, unit="text") as bar:
                encode = _encoder(self.emb.embedding_model, self.emb.embedding_device, self.emb.embedding_backend,
                                  self.emb.embedding_batch_size, self.emb.embedding_precision)
                vectors = encode_all(encode, new, on_progress=bar.update)
            self._known.update(zip(new, vectors, strict=True))
        if not texts:
            return np.zeros((0, self.dimension), dtype=np.float32)
        return np.stack([self._known[t] for t in texts])


@dataclass(frozen=True)
class _Read:
    """What a Load records of its input: the files, and the environments its tasks come from."""

    files: list[str]
    environments: list[str]


def _prepare(data_dir: Path, dataset: Dataset, split: str, limit: int | None, extractor: Extractor | None,
             progress: BuildProgress) -> tuple[DatasetSummary, GraphRows, _Read]:
    """Read + extract + conceptualise one dataset: its summary so far, its rows, its input."""
    progress.phase(f"{dataset.value}/{split}: read and extract")
    started = time.perf_counter()
    summary = DatasetSummary(dataset.value, split)
    stream, report = read_dataset(dataset, data_dir, split, limit=limit, extractor=extractor)
    records = list(stream)
    rows = build_rows(records)
    summary.seconds["read_extract"] = round(time.perf_counter() - started, 2)
    summary.files, summary.records, summary.tasks_read = len(report.files), report.records, len(records)
    summary.skipped, summary.adjusted = list(report.skipped), dict(report.adjusted)
    summary.events, summary.concepts = len(rows.events), len(rows.concepts)
    summary.subtasks = sum(len(t.steps) for t in rows.tasks)
    progress.phase(f"{dataset.value}/{split}: {summary.tasks_read:,} tasks, {summary.subtasks:,} subtasks, "
                   f"{summary.events:,} events, {summary.concepts:,} concepts ({summary.seconds['read_extract']} s)")
    # The leak guard compares these with an evaluated split's environments (kg_schema.splits).
    environments = sorted({e for r in records if (e := r.scene or r.scan)})
    return summary, rows, _Read(sorted(report.files), environments)


def _load_uid(dataset: Dataset, split: str) -> str:
    return f"{dataset.value}:{split}:{datetime.now(UTC).isoformat()}"


def _ingest_one(loader: Loader, data_dir: Path, dataset: Dataset, split: str, emb: EmbeddingConfig,
                limit: int | None, progress: BuildProgress, extractor: Extractor | None,
                embed: BuildEmbeddings) -> DatasetSummary:
    started = time.perf_counter()
    summary, rows, read = _prepare(data_dir, dataset, split, limit, extractor, progress)
    load_uid = _load_uid(dataset, split)
    loader.run(cypher.START_LOAD, uid=load_uid, dataset=dataset.value, split=split, files=read.files[:1000],
               model=emb.embedding_model, method="cypher", environments=read.environments)
    status = "failed"
    try:
        t_embed = 0.0
        existing = loader.existing_events(dataset)
        event_rows: list[dict[str, Any]] = [e.props() | {"concept_uid": e.concept_uid, "embedding": None}
                                            for e in rows.events.values()]
        to_embed = [r for r in event_rows if existing.get(r["uid"]) != r["text"]]
        t0 = time.perf_counter()
        event_vectors = embed([r["text"] for r in to_embed], f"{dataset.value}: embed events")
        for row, vector in zip(to_embed, event_vectors.tolist(), strict=True):
            row["embedding"] = vector
        t_embed += time.perf_counter() - t0
        summary.events_embedded = len(to_embed)
        progress.phase(f"{dataset.value}: write events and concepts")
        loader.write_events(dataset, event_rows)

        done = loader.existing_tasks(dataset, split)
        new_tasks = [t for t in rows.tasks if t.uid not in done]
        t0 = time.perf_counter()
        task_vectors = embed([t.text for t in new_tasks], f"{dataset.value}: embed tasks").tolist()
        t_embed += time.perf_counter() - t0
        progress.phase(f"{dataset.value}: write tasks and their STEP sequences")
        loader.write_tasks(dataset, [{"uid": t.uid, "props": t.props(), "steps": t.steps, "embedding": v}
                                     for t, v in zip(new_tasks, task_vectors, strict=True)])
        summary.tasks_written = len(new_tasks)
        loader.fill_step_ends(dataset, split, {t.uid: [s["end_objects"] for s in t.steps]
                                               for t in rows.tasks if t.uid in done})
        progress.phase(f"{dataset.value}: write NEXT (events and concepts)")
        summary.event_next, summary.concept_next = loader.derive_next(dataset)
        progress.phase(f"{dataset.value}: write ENDS_NEAR and durations (events and concepts)")
        summary.ends_near = loader.derive_ends(dataset)
        summary.seconds["embed"] = round(t_embed, 2)
        status = "complete"
    finally:
        summary.seconds["load"] = round(loader.timings.pop("load", 0.0), 2)
        summary.seconds["total"] = round(time.perf_counter() - started, 2)
        loader.run(cypher.FINISH_LOAD, uid=load_uid, status=status,
                   counts=json.dumps(summary.counts()), duration_s=summary.seconds["total"])
    return summary


def _build_by_import(driver: neo4j.Driver, database: str, server: LocalNeo4j, data_dir: Path,
                     datasets: list[Dataset], split: str, emb: EmbeddingConfig, limit: int | None,
                     progress: BuildProgress, extractor: Extractor | None, dimension: int) -> BuildReport:
    """Everything read and embedded first; then one offline import of all datasets, then the schema."""
    parts, summaries, files_read = [], [], {}
    seconds: dict[str, float] = {"read_extract": 0.0, "embed": 0.0}
    embed = BuildEmbeddings(emb, progress, dimension)
    for dataset in datasets:
        summary, rows, read = _prepare(data_dir, dataset, split, limit, extractor, progress)
        t0 = time.perf_counter()
        event_vectors = embed([e.text for e in rows.events.values()], f"{dataset.value}: embed events")
        task_vectors = embed([t.text for t in rows.tasks], f"{dataset.value}: embed tasks")
        summary.seconds["embed"] = round(time.perf_counter() - t0, 2)
        summary.events_embedded, summary.tasks_written = len(rows.events), len(rows.tasks)
        seconds["read_extract"] += summary.seconds["read_extract"]
        seconds["embed"] += summary.seconds["embed"]
        parts.append(bulk_import.DatasetImport(dataset, rows, event_vectors, task_vectors))
        summaries.append(summary)
        files_read[dataset] = read

    folder = server.home / "import" / "eventkg-build"
    t0 = time.perf_counter()
    progress.phase(f"write: import files into {folder}")
    written = bulk_import.write_import_files(folder, parts, progress=progress)
    seconds["import_files"] = time.perf_counter() - t0
    for summary in summaries:
        summary.event_next, summary.concept_next = written.counts[summary.dataset]
    info = {"datasets": [d.value for d in datasets], "split": split, "started_at": datetime.now(UTC).isoformat()}
    progress.phase(f"import: neo4j-admin into {server.home} (the server restarts; log {folder / 'import.log'})")
    seconds.update(bulk_import.run_import(server, database, written, info, folder / "import.log"))
    reset_bookmarks(driver, database)
    progress.phase("indexes: constraints and vector index population")
    t0 = time.perf_counter()
    Migrator(driver, database, MIGRATIONS_DIR, dimension).migrate()  # constraints + vector index population
    seconds["index"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    ends = Loader(driver, database, progress=progress)
    for summary, part in zip(summaries, parts, strict=True):
        progress.phase(f"{part.dataset.value}: write ENDS_NEAR and durations (events and concepts)")
        ends.fill_step_ends(part.dataset, split, {t.uid: [s["end_objects"] for s in t.steps] for t in part.rows.tasks})
        summary.ends_near = ends.derive_ends(part.dataset)
    seconds["ends"] = time.perf_counter() - t0
    seconds["load"] = sum(seconds[k] for k in IMPORT_PHASES)
    for dataset, summary in zip(datasets, summaries, strict=True):
        summary.seconds["load"] = round(seconds["load"], 2)  # one import for all datasets
        uid = _load_uid(dataset, split)
        driver.execute_query(cypher.START_LOAD, uid=uid, dataset=dataset.value, split=split,
                             files=files_read[dataset].files[:1000], model=emb.embedding_model,
                             method="import", environments=files_read[dataset].environments, database_=database)
        driver.execute_query(cypher.FINISH_LOAD, uid=uid, status="complete", counts=json.dumps(summary.counts()),
                             duration_s=round(sum(seconds.values()), 2), database_=database)
    bulk_import.finish(server, folder)
    return BuildReport("import", summaries, {k: round(v, 2) for k, v in seconds.items()},
                       texts_encoded=embed.encoded)
