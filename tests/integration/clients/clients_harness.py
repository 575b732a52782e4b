"""Helpers of the client tests: the live services (a kg_api with an API key over the package's
graph, a kg_api whose Neo4j is gone, the planner, a planner whose kg_api is gone), the graph's truth
as a JSON file the TypeScript and Go tests read, and running a child test runner whose summary must
show tests that ran."""

from __future__ import annotations

import json
import os
import re
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kg_schema.paths import PROJECT_ROOT
from tests.integration.kg_api.kg_api_harness import GraphTruth

CLIENTS = PROJECT_ROOT / "clients"
API_KEY = "clients-test-key"


@dataclass(frozen=True)
class Live:
    kg_url: str
    planner_url: str
    down_kg_url: str
    down_planner_url: str
    facts_file: Path

    def env(self) -> dict[str, str]:
        return {**os.environ, "EVENTKG_KG_API_URL": self.kg_url, "EVENTKG_PLANNER_URL": self.planner_url,
                "EVENTKG_DOWN_KG_API_URL": self.down_kg_url, "EVENTKG_DOWN_PLANNER_URL": self.down_planner_url,
                "EVENTKG_API_KEY": API_KEY,
                "EVENTKG_TEST_FACTS": str(self.facts_file)}


def _unique(truth: GraphTruth, query: str, **params: Any) -> dict[str, Any]:
    rows = truth.rows(query, **params)
    assert rows, f"no row for {query}"
    return rows[0]


def graph_facts(truth: GraphTruth) -> dict[str, Any]:
    """Facts read with plain Cypher from STEP (the recorded sequences), not through the services."""
    # An ALFRED event with several successors whose text no other event has (so the exact-text
    # retrieval has one best hit).
    busiest = truth.busiest_events("alfred", n=20)
    texts = [r["text"] for r in truth.rows("MATCH (e:Event) RETURN e.text AS text")]
    event = next(e for e in busiest if texts.count(e["text"]) == 1)
    task = _unique(truth, "MATCH (t:Task {dataset: 'alfred'}) WHERE t.n_steps >= 4 "
                          "AND COUNT { MATCH (o:Task) WHERE o.text = t.text } = 1 "
                          "RETURN t.uid AS uid, t.text AS text ORDER BY t.uid LIMIT 1")
    r2r = _unique(truth, "MATCH (e:R2REvent) WHERE size(e.text) > 25 "
                         "AND COUNT { MATCH (o:Event) WHERE o.text = e.text } = 1 "
                         "RETURN e.text AS text ORDER BY e.uid LIMIT 1")
    concept = truth.busiest_concept("alfred")
    labels = {r["label"]: r["n"] for r in truth.rows("MATCH (n) UNWIND labels(n) AS label "
                                                     "RETURN label, count(*) AS n")}
    return {
        "event": {"uid": event["uid"], "text": event["text"], "dataset": "alfred",
                  "successors": [{"uid": u, "count": n} for u, n in truth.successors(event["uid"])],
                  "predecessors": [{"uid": u, "count": n} for u, n in truth.predecessors(event["uid"])]},
        "task": {"uid": task["uid"], "text": task["text"], "dataset": "alfred",
                 "steps": [{"i": i, "text": t, "event": e} for i, t, e in truth.sequence(task["uid"])]},
        "concept": {"key": concept["key"], "dataset": "alfred",
                    "successors": [{"uid": u, "count": n} for u, n in truth.concept_successors(concept["uid"])],
                    "ends": [{"name": name, "count": n} for name, n, _ in truth.ends(concept["uid"])["objects"]]},
        "labels": {k: v for k, v in labels.items() if k in
                   ("Event", "Task", "Concept", "AlfredEvent", "R2REvent", "ReverieEvent", "AlfredTask")},
        "r2r_text": r2r["text"],
    }


def write_facts(truth: GraphTruth, path: Path) -> Path:
    path.write_text(json.dumps(graph_facts(truth), indent=1))
    return path


@dataclass(frozen=True)
class ChildRun:
    passed: int
    failed: int
    skipped: int
    output: str


def run_child(argv: list[str], cwd: Path, env: dict[str, str],
              timeout_s: float = 480) -> subprocess.CompletedProcess[str]:
    return subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout_s)


def node_summary(output: str) -> ChildRun:
    """node --test's TAP summary: `# tests N`, `# pass N`, `# fail N`, `# skipped N`, `# todo N`."""
    def n(name: str) -> int:
        m = re.search(rf"^# {name} (\d+)$", output, re.M)
        assert m, f"no '# {name}' in node's output:\n{output[-3000:]}"
        return int(m.group(1))
    return ChildRun(n("pass"), n("fail") + n("cancelled"), n("skipped") + n("todo"), output)


def go_summary(output: str) -> ChildRun:
    """go test -v: one `--- PASS/FAIL/SKIP: Name` per test and subtest."""
    return ChildRun(len(re.findall(r"^\s*--- PASS: ", output, re.M)), len(re.findall(r"^\s*--- FAIL: ", output, re.M)),
                    len(re.findall(r"^\s*--- SKIP: ", output, re.M)), output)
