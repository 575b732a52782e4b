"""Ingest into a real Neo4j: contents against the source records, idempotence, kill-and-resume, bad input."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from kg_schema.graph import Dataset, task_uid
from kg_schema.settings import EmbeddingConfig
from services.ingest.pipeline import ingest
from services.ingest.readers import read_dataset
from services.ingest.stats import graph_stats
from tests.conftest import DATA_DIR
from tests.integration.ingest.graph_fingerprint import fingerprint

pytestmark = pytest.mark.integration
EMB = EmbeddingConfig(_env_file=None)  # type: ignore[call-arg]


def _ingest(driver, datasets, limit, data_dir: Path = DATA_DIR, split: str = "train"):
    return ingest(driver, "neo4j", data_dir, datasets, split, EMB, limit=limit, progress=False).datasets


def test_alfred_tasks_match_the_trajectory_files(graph_db):
    [summary] = _ingest(graph_db, [Dataset.ALFRED], limit=60)
    assert summary.tasks_written == summary.tasks_read == 60
    # Check against the raw JSON, read here independently of the reader.
    checked = 0
    for traj_file in sorted((DATA_DIR / "alfred/json_2.1.0/train").glob("*/*/traj_data.json"))[:5]:
        traj = json.loads(traj_file.read_text())
        goals = [g["discrete_action"] for g in traj["plan"]["high_pddl"] if g["discrete_action"]["action"] != "NoOp"]
        for j, ann in enumerate(traj["turk_annotations"]["anns"]):
            if len(ann["high_descs"]) != len(goals):
                continue
            source = f"{traj_file.parent.parent.name}/{traj_file.parent.name}/ann{j}"
            rows = graph_db.execute_query(
                "MATCH (t:Task {uid: $uid})-[s:STEP]->(e:Event) RETURN t.text AS task, s.text AS text, "
                "e.action AS action, e.args AS args ORDER BY s.i", uid=task_uid("alfred", "train", source))[0]
            if not rows:
                continue  # beyond the limit
            assert rows[0]["task"] == ann["task_desc"].strip()
            assert [r["text"] for r in rows] == [d.strip() for d in ann["high_descs"]]
            assert [r["action"] for r in rows] == [g["action"] for g in goals]
            checked += 1
    assert checked >= 5
    stats = graph_stats(graph_db, "neo4j")
    assert stats["datasets"]["alfred"]["tasks"] == 60
    assert stats["datasets"]["alfred"]["d_avg"] > 1
    assert stats["nodes"]["AlfredEvent"] == stats["datasets"]["alfred"]["events"]


@pytest.mark.parametrize("dataset", [Dataset.R2R, Dataset.REVERIE])
def test_vln_tasks_match_the_reader(graph_db, dataset):
    [summary] = _ingest(graph_db, [dataset], limit=50)
    records, _ = read_dataset(dataset, DATA_DIR, "train", limit=50)
    records = list(records)
    assert summary.tasks_written == len(records) == 50
    for rec in records[:10]:
        rows = graph_db.execute_query(
            "MATCH (t:Task {uid: $uid})-[s:STEP]->(e:Event) RETURN t.text AS task, s.text AS text ORDER BY s.i",
            uid=task_uid(dataset, "train", rec.source_id))[0]
        assert rows[0]["task"] == rec.text.strip()
        assert [r["text"] for r in rows] == [s.text.strip() for s in rec.subtasks if s.text.strip()]


def test_next_counts_equal_consecutive_steps(graph_db):
    _ingest(graph_db, [Dataset.ALFRED, Dataset.R2R], limit=80)
    # Recount consecutive pairs straight from STEP and compare with the stored NEXT.
    expected = {(r["a"], r["b"]): r["n"] for r in graph_db.execute_query(
        "MATCH (t:Task)-[s1:STEP]->(a), (t)-[s2:STEP]->(b) WHERE s2.i = s1.i + 1 "
        "RETURN a.uid AS a, b.uid AS b, count(*) AS n")[0]}
    stored = {(r["a"], r["b"]): (r["n"], r["p"]) for r in graph_db.execute_query(
        "MATCH (a:Event)-[r:NEXT]->(b:Event) RETURN a.uid AS a, b.uid AS b, r.count AS n, r.probability AS p")[0]}
    assert {k: v[0] for k, v in stored.items()} == expected
    out: dict[str, float] = {}
    for (a, _), (_, p) in stored.items():
        out[a] = out.get(a, 0.0) + p
    assert all(abs(total - 1.0) < 1e-9 for total in out.values())
    concept_total = graph_db.execute_query("MATCH (:Concept)-[r:NEXT]->(:Concept) RETURN sum(r.count) AS n")[0][0]["n"]
    assert concept_total == sum(expected.values())


def test_reingest_is_idempotent(graph_db):
    _ingest(graph_db, list(Dataset), limit=40)
    first = fingerprint(graph_db)
    summaries = _ingest(graph_db, list(Dataset), limit=40)
    assert all(s.tasks_written == 0 and s.events_embedded == 0 for s in summaries)
    assert fingerprint(graph_db) == first
    assert first["embedded"] == 0
    loads = graph_db.execute_query("MATCH (l:Load) RETURN l.status AS s, l.counts AS c")[0]
    assert len(loads) == 6 and {r["s"] for r in loads} == {"complete"}


def _cli(server, *args: str) -> list[str]:
    return [sys.executable, "-m", "cli", "ingest", "--data", str(DATA_DIR), *args]


def test_killed_ingest_resumes_to_the_clean_graph(graph_db, neo4j_server):
    args = ("--datasets", "alfred", "--limit", "400", "--batch-size", "4", "--quiet")
    proc = subprocess.Popen(_cli(neo4j_server, *args), env=neo4j_server.env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        written = 0
        while time.monotonic() < deadline and proc.poll() is None:
            written = graph_db.execute_query("MATCH (t:Task) RETURN count(t) AS n")[0][0]["n"]
            if written >= 40:
                break
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert 40 <= written < 400, f"the ingest was not caught mid-load ({written} tasks)"
    # No task is half-written: every task present has all its steps.
    partial = graph_db.execute_query(
        "MATCH (t:Task) WHERE COUNT { (t)-[:STEP]->() } <> t.n_steps RETURN count(t) AS n")[0][0]["n"]
    assert partial == 0
    resumed = subprocess.run(_cli(neo4j_server, *args), env=neo4j_server.env(), capture_output=True, text=True,
                             timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    after_resume = fingerprint(graph_db)

    graph_db.execute_query("MATCH (n) WHERE NOT n:SchemaMigration DETACH DELETE n")
    clean = subprocess.run(_cli(neo4j_server, *args), env=neo4j_server.env(), capture_output=True, text=True,
                           timeout=600)
    assert clean.returncode == 0, clean.stderr
    assert fingerprint(graph_db) == after_resume


def test_malformed_records_are_reported_and_skipped(graph_db, tmp_path):
    data = tmp_path / "data"
    src = sorted((DATA_DIR / "alfred/json_2.1.0/train").glob("*/*/traj_data.json"))[:3]
    for i, f in enumerate(src):
        dest = data / "alfred/json_2.1.0/train" / f.parent.parent.name / f.parent.name
        dest.mkdir(parents=True)
        if i == 1:
            traj = json.loads(f.read_text())
            del traj["turk_annotations"]
            (dest / "traj_data.json").write_text(json.dumps(traj))
        else:
            shutil.copy(f, dest / "traj_data.json")
    [summary] = _ingest(graph_db, [Dataset.ALFRED], limit=None, data_dir=data)
    assert summary.skipped and src[1].parent.name in summary.skipped[0]
    good = sum(len(json.loads(f.read_text())["turk_annotations"]["anns"]) for k, f in enumerate(src) if k != 1)
    assert summary.tasks_written + sum(summary.adjusted.get(k, 0) for k in summary.adjusted if "skip" in k) <= good
    assert graph_db.execute_query("MATCH (t:Task) RETURN count(t) AS n")[0][0]["n"] == summary.tasks_written > 0


def test_cli_errors_name_the_path(neo4j_server, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "cli", "ingest", "--data", str(tmp_path / "nowhere")],
                          capture_output=True, text=True, env=neo4j_server.env(), timeout=120)
    assert proc.returncode == 2
    assert "nowhere" in proc.stderr and "Traceback" not in proc.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    proc = subprocess.run([sys.executable, "-m", "cli", "ingest", "--data", str(empty), "--datasets", "r2r"],
                          capture_output=True, text=True, env=neo4j_server.env(), timeout=120)
    assert proc.returncode == 2
    assert "r2r" in proc.stderr.lower() and "Traceback" not in proc.stderr


def test_stats_cli_json(graph_db, neo4j_server):
    _ingest(graph_db, [Dataset.REVERIE], limit=30)
    proc = subprocess.run([sys.executable, "-m", "cli", "kg", "stats", "--json"], capture_output=True,
                          text=True, env=neo4j_server.env(), timeout=120)
    assert proc.returncode == 0, proc.stderr
    stats = json.loads(proc.stdout)
    assert set(stats) >= {"nodes", "relationships", "datasets", "indexes"}
    assert set(stats["datasets"]["reverie"]) >= {"tasks", "events", "subtasks", "d_avg"}
    assert stats["datasets"]["reverie"]["tasks"] == 30
    assert {i["state"] for i in stats["indexes"]} == {"ONLINE"}
    assert {i["dimension"] for i in stats["indexes"]} == {384}
