"""Graph statistics (`eventkg kg stats`), read from the graph itself."""

from __future__ import annotations

import json
from typing import Any

import neo4j

from kg_schema import cypher


def graph_stats(driver: neo4j.Driver, database: str, loads: int = 10) -> dict[str, Any]:
    def read(query: str, **params: Any) -> list[dict]:
        records, _, _ = driver.execute_query(query, params, database_=database, routing_=neo4j.RoutingControl.READ)
        return [r.data() for r in records]

    datasets = {}
    for r in read(cypher.DATASET_STATS):
        datasets[r["dataset"]] = {
            "tasks": r["tasks"], "events": r["events"], "concepts": r["concepts"], "subtasks": r["subtasks"],
            "subtasks_per_task": round(r["subtasks"] / r["tasks"], 3) if r["tasks"] else 0.0,
            "d_avg": round(r["d_avg"], 3) if r["d_avg"] is not None else None,
        }
    load_rows = read(cypher.LATEST_LOADS, limit=loads)
    for row in load_rows:
        row["counts"] = json.loads(row["counts"]) if row["counts"] else None
    return {
        "nodes": {r["name"]: r["n"] for r in read(cypher.LABEL_COUNTS)},
        "relationships": {r["name"]: r["n"] for r in read(cypher.RELATIONSHIP_COUNTS)},
        "datasets": datasets,
        "indexes": read(cypher.VECTOR_INDEXES),
        "loads": load_rows,
    }


def format_stats(stats: dict[str, Any]) -> str:
    lines = ["nodes:"] + [f"  {k:<16} {v:>9,}" for k, v in stats["nodes"].items()]
    lines += ["relationships:"] + [f"  {k:<16} {v:>9,}" for k, v in stats["relationships"].items()]
    lines.append("datasets:")
    header = f"  {'dataset':<10}{'tasks':>9}{'events':>9}{'concepts':>9}{'subtasks':>10}{'per task':>9}{'D_avg':>8}"
    lines.append(header)
    for name, d in stats["datasets"].items():
        lines.append(f"  {name:<10}{d['tasks']:>9,}{d['events']:>9,}{d['concepts']:>9,}{d['subtasks']:>10,}"
                     f"{d['subtasks_per_task']:>9}{d['d_avg'] if d['d_avg'] is not None else '-':>8}")
    lines.append("vector indexes:")
    lines += [f"  {i['name']:<26} {i['state']:<8} dim {i['dimension']}" for i in stats["indexes"]]
    return "\n".join(lines)
