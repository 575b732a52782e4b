"""The ingest pipeline: read + extract -> conceptualise -> embed -> load, per dataset, with provenance."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import neo4j

from kg_schema import cypher
from kg_schema.embedding import embed, model_dimension
from kg_schema.graph import Dataset
from kg_schema.migrations import Migrator
from kg_schema.paths import MIGRATIONS_DIR
from kg_schema.settings import EmbeddingConfig
from services.ingest.extract import Extractor
from services.ingest.graph_build import build_rows
from services.ingest.load import Loader
from services.ingest.readers import read_dataset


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
    skipped: list[str] = field(default_factory=list)
    adjusted: dict[str, int] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def written(self) -> int:
        """Nodes + relationships this load wrote (events, concepts, tasks; IS_A, STEP, NEXT)."""
        steps = self.subtasks if self.tasks_written == self.tasks_read else 0
        return (self.events + self.concepts + self.tasks_written + self.events + steps
                + self.event_next + self.concept_next)

    @property
    def load_rate(self) -> float:
        return self.written / self.seconds["load"] if self.seconds.get("load") else 0.0

    def counts(self) -> dict[str, Any]:
        out = {k: v for k, v in self.__dict__.items() if k not in ("skipped", "dataset", "split")}
        out["skipped"] = len(self.skipped)
        return out


def _progress(enabled: bool) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm


def ingest(driver: neo4j.Driver, database: str, data_dir: Path, datasets: list[Dataset], split: str,
           emb: EmbeddingConfig, limit: int | None = None, progress: bool = True,
           batch_size: int = 2000, extractor: Extractor | None = None) -> list[DatasetSummary]:
    """Load each dataset's split; `extractor` splits R2R/REVERIE paragraphs (default rule-based)."""
    dimension = model_dimension(emb.embedding_model, emb.embedding_device)
    Migrator(driver, database, MIGRATIONS_DIR, dimension).migrate()
    loader = Loader(driver, database, batch_size=batch_size, progress=_progress(progress))
    return [_ingest_one(loader, data_dir, d, split, emb, limit, progress, extractor) for d in datasets]


def _embed(texts: list[str], emb: EmbeddingConfig, progress: bool) -> list[list[float]]:
    if not texts:
        return []
    vectors = embed(texts, emb.embedding_model, emb.embedding_device, emb.embedding_batch_size, progress=progress)
    return vectors.tolist()


def _ingest_one(loader: Loader, data_dir: Path, dataset: Dataset, split: str, emb: EmbeddingConfig,
                limit: int | None, progress: bool, extractor: Extractor | None) -> DatasetSummary:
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

    load_uid = f"{dataset.value}:{split}:{datetime.now(UTC).isoformat()}"
    loader.run(cypher.START_LOAD, uid=load_uid, dataset=dataset.value, split=split,
                  files=sorted(report.files)[:1000], model=emb.embedding_model)
    status = "failed"
    try:
        t_embed = 0.0
        existing = loader.existing_events(dataset)
        event_rows = [e.props() | {"concept_uid": e.concept_uid, "embedding": None} for e in rows.events.values()]
        to_embed = [r for r in event_rows if existing.get(r["uid"]) != r["text"]]
        t0 = time.perf_counter()
        for row, vector in zip(to_embed, _embed([r["text"] for r in to_embed], emb, progress), strict=True):
            row["embedding"] = vector
        t_embed += time.perf_counter() - t0
        summary.events_embedded = len(to_embed)
        loader.write_events(dataset, event_rows)

        done = loader.existing_tasks(dataset, split)
        new_tasks = [t for t in rows.tasks if t.uid not in done]
        t0 = time.perf_counter()
        task_vectors = _embed([t.text for t in new_tasks], emb, progress)
        t_embed += time.perf_counter() - t0
        loader.write_tasks(dataset, [{"uid": t.uid, "props": t.props(), "steps": t.steps, "embedding": v}
                                     for t, v in zip(new_tasks, task_vectors, strict=True)])
        summary.tasks_written = len(new_tasks)
        summary.__dict__.update(loader.derive_next(dataset))
        summary.seconds["embed"] = round(t_embed, 2)
        status = "complete"
    finally:
        summary.seconds["load"] = round(loader.timings.pop("load", 0.0), 2)
        summary.seconds["total"] = round(time.perf_counter() - started, 2)
        loader.run(cypher.FINISH_LOAD, uid=load_uid, status=status,
                      counts=json.dumps(summary.counts()), duration_s=summary.seconds["total"])
    return summary
