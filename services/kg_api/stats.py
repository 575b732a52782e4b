"""Graph statistics (GET /v1/stats) and readiness (GET /readyz)."""

from __future__ import annotations

import asyncio
import json
from typing import Any

from kg_schema import cypher
from kg_schema.errors import StoreUnavailable
from kg_schema.graph import EVENT_INDEX, Dataset, event_label, task_label, vector_index_names
from services.kg_api import queries
from services.kg_api.schemas import DatasetStats, LoadRef, ModelInfo, StatsResponse
from services.kg_api.store import GraphStore
from services.web.health import Readiness


def _load_counts(load: dict[str, Any]) -> dict[str, Any]:
    raw = load.get("counts")
    if not raw:
        return {}
    try:
        counts = json.loads(raw) if isinstance(raw, str) else dict(raw)
    except (TypeError, ValueError):
        return {}
    return counts if isinstance(counts, dict) else {}


def _number(value: Any) -> float | None:
    return float(value) if isinstance(value, int | float) else None


def _latest_loads(loads: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Latest finished load of each dataset (rows arrive newest first)."""
    latest: dict[str, dict[str, Any]] = {}
    for load in loads:
        if load.get("status") in (None, "done", "finished", "ok", "complete", "completed"):
            latest.setdefault(str(load.get("dataset")), load)
    return latest


async def stats_response(store: GraphStore, model_name: str, dimension: int) -> StatsResponse:
    labels, rels, loads, indexes = await asyncio.gather(
        store.counts(cypher.LABEL_COUNTS), store.counts(cypher.RELATIONSHIP_COUNTS),
        store.read(queries.STATS_LOADS), store.vector_indexes())
    latest = _latest_loads(loads)
    computed: dict[str, dict[str, Any]] | None = None
    datasets: dict[str, DatasetStats] = {}
    for d in Dataset:
        counts = _load_counts(latest.get(d.value, {}))
        d_avg, mean_steps = _number(counts.get("d_avg")), _number(counts.get("mean_steps"))
        source = "load"
        if d_avg is None or mean_steps is None:
            if computed is None:  # a full STEP scan: only when no load recorded the numbers
                rows = await store.read(queries.STATS_STEPS_PER_DATASET)
                computed = {str(r["dataset"]): r for r in rows}
            row = computed.get(d.value, {})
            d_avg, mean_steps, source = _number(row.get("d_avg")), _number(row.get("mean_steps")), "graph"
        datasets[d.value] = DatasetStats(
            tasks=labels.get(task_label(d), 0), events=labels.get(event_label(d), 0),
            mean_steps=mean_steps, d_avg=d_avg, source=source)
    index_dim = next((r["dimension"] for r in indexes if r["name"] == EVENT_INDEX), None)
    graph_models = {str(load["model"]) for load in loads if load.get("model")}
    model = ModelInfo(name=model_name, dimension=dimension, index_dimension=index_dim,
                      graph_model=", ".join(sorted(graph_models)) or None)
    provenance = [load_ref(load) for load in loads if load.get("uid")]  # every Load has one (a constraint)
    return StatsResponse(labels=labels, relationships=rels, model=model, datasets=datasets, loads=provenance)


def load_ref(row: Any) -> LoadRef:
    """A Load row as the API shows it: scalars as text, the environment list as a list."""
    fields = {k: None if row.get(k) is None else str(row[k]) for k in LoadRef.model_fields if k != "environments"}
    envs = row.get("environments")
    return LoadRef(**fields, environments=None if envs is None else [str(e) for e in envs])


async def readiness(store: GraphStore, dimension: int | None) -> Readiness:
    checks: dict[str, str] = {}
    try:
        indexes = {row["name"]: row for row in await store.vector_indexes()}
        checks["neo4j"] = "ok"
    except StoreUnavailable as exc:
        checks["neo4j"] = str(exc)
        indexes = None
    checks["embedding_model"] = "ok" if dimension is not None else "not loaded"
    if indexes is not None:
        for name in vector_index_names():
            row = indexes.get(name)
            if row is None:
                checks[f"index {name}"] = "missing (run `eventkg migrate`)"
            elif row["state"] != "ONLINE":
                checks[f"index {name}"] = f"state {row['state']}"
            elif dimension is not None and row["dimension"] != dimension:
                checks[f"index {name}"] = f"dimension {row['dimension']}, but the model gives {dimension}"
            else:
                checks[f"index {name}"] = "ok"
    ready = all(v == "ok" for v in checks.values())
    return Readiness(status="ready" if ready else "unavailable", checks=checks)
