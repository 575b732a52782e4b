"""Plots of the graph's statistics for docs/kg.md (`eventkg kg report --out docs/img`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import neo4j

SUBTASKS_PER_TASK = """
MATCH (t:Task) RETURN t.dataset AS dataset, t.n_steps AS steps, count(*) AS tasks ORDER BY dataset, steps
"""
TOP_CONCEPT_TRANSITIONS = """
MATCH (a:Concept {dataset: $dataset})-[r:NEXT]->(b:Concept)
RETURN a.key AS a, b.key AS b, r.count AS count ORDER BY count DESC, a, b LIMIT $limit
"""


def _read(driver: neo4j.Driver, database: str, query: str, **params: Any) -> list[dict]:
    records, _, _ = driver.execute_query(query, params, database_=database, routing_=neo4j.RoutingControl.READ)
    return [r.data() for r in records]


def write_plots(driver: neo4j.Driver, database: str, out: Path, top: int = 12) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    written = []
    rows = _read(driver, database, SUBTASKS_PER_TASK)
    datasets = sorted({r["dataset"] for r in rows})
    fig, ax = plt.subplots(figsize=(8, 4))
    width = 0.8 / max(1, len(datasets))
    for k, name in enumerate(datasets):
        mine = [r for r in rows if r["dataset"] == name]
        total = sum(r["tasks"] for r in mine)
        ax.bar([r["steps"] + k * width for r in mine], [r["tasks"] / total for r in mine], width, label=name)
    ax.set_xlabel("subtasks per task")
    ax.set_ylabel("share of tasks")
    ax.set_title("Subtasks per task")
    ax.legend()
    fig.tight_layout()
    path = out / "subtasks_per_task.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)

    for name in datasets:
        trans = _read(driver, database, TOP_CONCEPT_TRANSITIONS, dataset=name, limit=top)
        if not trans:
            continue
        fig, ax = plt.subplots(figsize=(8, 0.35 * len(trans) + 1.2))
        labels = [f"{t['a']}  →  {t['b']}" for t in reversed(trans)]
        ax.barh(labels, [t["count"] for t in reversed(trans)])
        ax.set_xlabel("NEXT count")
        ax.set_title(f"{name}: most frequent concept transitions")
        fig.tight_layout()
        path = out / f"concept_transitions_{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written
