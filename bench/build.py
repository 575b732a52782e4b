"""`eventkg bench build`: the full graph build, timed by phase, into scratch servers.

Each load method gets its own throw-away local Neo4j (the project's jars, a temporary home, free
ports, the configured heap and page cache), so the measured build always starts from an empty
database and the configured server is never touched. The figures are compared with the issue's
limits in the same run.
"""

from __future__ import annotations

import secrets
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kg_schema.db import open_driver
from kg_schema.graph import Dataset
from kg_schema.settings import EmbeddingConfig, LocalNeo4jConfig, Neo4jConfig
from services.ingest.extract import make_extractor
from services.ingest.pipeline import IMPORT_PHASES, BuildReport, Method, ingest
from services.neo4j_local.project import local_server
from services.neo4j_local.server import LocalNeo4j, free_port

BUILD_LIMIT_S = 600.0  # the whole build under 10 minutes
BUILD_GOAL_S = 360.0  # the goal for the full fused train build on the 2-core machine
LOAD_RATE_LIMIT = 20_000.0  # nodes + relationships per second of load
TARGET_COLUMNS = {"build_under_600_s": "build <= 600 s", "build_under_360_s": "build <= 360 s",
                  "load_rate_at_least_20k": "load >= 20k/s"}  # a build's `targets` key -> its table column


@dataclass
class BuildBenchOptions:
    data_dir: Path
    datasets: list[Dataset]
    split: str = "train"
    limit: int | None = None
    methods: tuple[Method, ...] = ("import",)
    extractor: str = "rule"
    progress: bool = True


def scratch_server(root: Path, heap: str, pagecache: str) -> LocalNeo4j:
    """A throw-away local Neo4j under `root` (the project's jars, free ports), not started."""
    home = root / "neo4j"
    home.mkdir(parents=True)
    (home / "lib").symlink_to(local_server(LocalNeo4jConfig()).lib_dir.resolve())
    return LocalNeo4j(home=home, lib_dir=home / "lib", bolt_port=free_port(), http_port=free_port(),
                      heap=heap, pagecache=pagecache, browser=False)


def _one_build(method: Method, opts: BuildBenchOptions, emb: EmbeddingConfig) -> dict[str, Any]:
    cfg = LocalNeo4jConfig()
    root = Path(tempfile.mkdtemp(prefix=f"eventkg-bench-build-{method}-"))
    server = scratch_server(root, cfg.neo4j_heap, cfg.neo4j_pagecache)
    password = secrets.token_urlsafe(12)
    try:
        server.set_initial_password(password)
        server.start(timeout=cfg.neo4j_start_timeout)
        neo4j_cfg = Neo4jConfig(neo4j_uri=server.bolt_uri, neo4j_user="neo4j",
                                neo4j_password=password, neo4j_database="neo4j")
        with open_driver(neo4j_cfg) as driver:
            report = ingest(driver, "neo4j", opts.data_dir, opts.datasets, opts.split, emb, limit=opts.limit,
                            progress=opts.progress, extractor=make_extractor(opts.extractor), method=method,
                            server=server if method == "import" else None)
        return _result(report)
    finally:
        server.stop()
        shutil.rmtree(root, ignore_errors=True)


def _result(report: BuildReport) -> dict[str, Any]:
    sec = report.seconds
    out: dict[str, Any] = {
        "method": report.method,
        "seconds": sec,
        "written": report.written,
        "load_rate": round(report.load_rate),
        "datasets": {s.dataset: {"tasks": s.tasks_written, "events": s.events, "embedded": s.events_embedded,
                                 "written": s.written, "seconds": s.seconds} for s in report.datasets},
        # Texts that got a vector, and the distinct ones the model ran for (a repeat is embedded once).
        "texts_embedded": sum(s.events_embedded + s.tasks_written for s in report.datasets),
        "texts_encoded": report.texts_encoded,
    }
    if report.method == "import":
        out["import_tool_rate"] = round(report.written / sec["import_tool"]) if sec.get("import_tool") else 0
    out["targets"] = {
        "build_under_600_s": sec["total"] <= BUILD_LIMIT_S,
        "build_under_360_s": sec["total"] <= BUILD_GOAL_S,
        "load_rate_at_least_20k": report.load_rate >= LOAD_RATE_LIMIT,
    }
    return out


def run_build_bench(opts: BuildBenchOptions) -> dict[str, Any]:
    emb = EmbeddingConfig()
    from kg_schema.embedding import resolve_precision

    results = [_one_build(m, opts, emb) for m in opts.methods]
    return {
        "data_dir": str(opts.data_dir), "split": opts.split, "datasets": [d.value for d in opts.datasets],
        "limit": opts.limit, "model": emb.embedding_model,
        "precision": resolve_precision(emb.embedding_precision, emb.embedding_device),
        "limits": {"build_s": BUILD_LIMIT_S, "build_goal_s": BUILD_GOAL_S, "load_rate": LOAD_RATE_LIMIT},
        "builds": results,
    }


def format_table(result: dict[str, Any]) -> str:
    phases = ["read_extract", "embed", "load", "total"]
    head = ["method", *[p.replace("_", "+") + " s" for p in phases], "written", "load rate /s",
            *TARGET_COLUMNS.values()]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for b in result["builds"]:
        s, t = b["seconds"], b["targets"]
        cells = [b["method"], *[f"{s[p]:,.1f}" for p in phases], f"{b['written']:,}", f"{b['load_rate']:,}",
                 *("yes" if t[key] else "no" for key in TARGET_COLUMNS)]
        lines.append("| " + " | ".join(cells) + " |")
    for b in result["builds"]:
        if b["method"] == "import":
            s = b["seconds"]
            parts = ", ".join(f"{p.replace('_', ' ')} {s[p]:.1f} s" for p in IMPORT_PHASES)
            lines.append(f"\nimport load phase: {parts}; the import tool alone wrote {b['import_tool_rate']:,}/s")
    return "\n".join(lines)
