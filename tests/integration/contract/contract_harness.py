"""Helpers of the contract tests: schemathesis (its CLI: every check, a fixed seed, a bounded number of
cases, a JSON report) against a live service; a request for every operation of an OpenAPI document,
made from the document's own examples; and what the graph holds, to show it unchanged."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import neo4j

SEED = 20261215
API_KEY = "contract-test-key"


@dataclass(frozen=True)
class FuzzRun:
    report: dict[str, Any]
    output: str

    @property
    def generated(self) -> int:
        return int(self.report["test_cases"]["generated"])

    def summary(self) -> str:
        return (f"exit {self.report['exit_code']}, {self.generated} cases, failures {self.report['failures']}, "
                f"errors {self.report['errors']}\n{self.output[-12000:]}")


def run_schemathesis(base_url: str, max_examples: int, workdir: Path,
                     headers: dict[str, str] | None = None) -> FuzzRun:
    """`st run` with --checks all, the phases examples, coverage, fuzzing (and stateful where links
    apply), positive and negative cases; deterministic (no example database either), so a failure
    reproduces."""
    report = workdir / "report.json"
    argv = [sys.executable, "-m", "schemathesis.cli", "run",
            f"{base_url}/openapi.json", "--checks", "all", "--seed", str(SEED), "--max-examples", str(max_examples),
            "--generation-deterministic", "--workers", "1",
            "--continue-on-failure", "--no-color", "--report", "json", "--report-json-path", str(report)]
    for name, value in (headers or {}).items():
        argv += ["-H", f"{name}: {value}"]
    done = subprocess.run(argv, cwd=workdir, capture_output=True, text=True, timeout=1800)
    assert report.exists(), f"schemathesis wrote no report (exit {done.returncode}):\n{done.stdout}\n{done.stderr}"
    return FuzzRun(json.loads(report.read_text()), done.stdout + done.stderr)


# ---- a request per operation, from the document's examples -------------------------------------------

def _resolve(doc: dict[str, Any], schema: dict[str, Any]) -> dict[str, Any]:
    while "$ref" in schema:
        schema = doc["components"]["schemas"][schema["$ref"].rsplit("/", 1)[1]]
    return schema


def _example(doc: dict[str, Any], spec: dict[str, Any]) -> Any:
    if spec.get("examples"):
        return spec["examples"][0]
    schema = _resolve(doc, spec.get("schema", spec))
    if schema.get("examples"):
        return schema["examples"][0]
    if schema.get("enum"):
        return schema["enum"][0]
    raise AssertionError(f"no example in {spec}")


@dataclass(frozen=True)
class Operation:
    method: str
    path: str  # with its path parameters filled in
    params: dict[str, Any]
    body: Any

    def __str__(self) -> str:
        return f"{self.method.upper()} {self.path}"


def operations(doc: dict[str, Any], prefix: str = "/v1/") -> list[Operation]:
    """Every operation under `prefix`, with its required parameters and its body from the examples."""
    out = []
    for template, methods in doc["paths"].items():
        if not template.startswith(prefix):
            continue
        for method, spec in methods.items():
            path, params = template, {}
            for param in spec.get("parameters", []):
                if param["in"] == "path":
                    path = path.replace("{" + param["name"] + "}", str(_example(doc, param)))
                elif param.get("required"):
                    params[param["name"]] = _example(doc, param)
            body = spec.get("requestBody", {}).get("content", {}).get("application/json")
            out.append(Operation(method, path, params, _example(doc, body["schema"]) if body else None))
    return out


# ---- the graph, before and after ---------------------------------------------------------------------

SENTINEL = {"uid": "contract:sentinel", "value": "untouched: O'Brien \"quoted\" \\ back"}


def plant_sentinel(driver: neo4j.Driver, database: str) -> None:
    driver.execute_query("MERGE (s:Sentinel {uid: $uid}) SET s.value = $value", SENTINEL, database_=database)


def fingerprint(driver: neo4j.Driver, database: str) -> dict[str, Any]:
    """Counts per label and relationship type, the property keys, labels and types the database has
    ever seen (a SET or CREATE by an injection adds to them), and the sentinel node."""
    def rows(query: str) -> list[dict[str, Any]]:
        return [r.data() for r in driver.execute_query(query, database_=database)[0]]
    return {
        "nodes": rows("MATCH (n) RETURN count(n) AS n")[0]["n"],
        "relationships": rows("MATCH ()-[r]->() RETURN count(r) AS n")[0]["n"],
        "labels": {r["label"]: r["n"] for r in rows("MATCH (n) UNWIND labels(n) AS label RETURN label, count(*) AS n")},
        "types": {r["t"]: r["n"] for r in rows("MATCH ()-[r]->() RETURN type(r) AS t, count(*) AS n")},
        "property_keys": sorted(r["propertyKey"] for r in rows("CALL db.propertyKeys()")),
        "known_labels": sorted(r["label"] for r in rows("CALL db.labels()")),
        "known_types": sorted(r["relationshipType"] for r in rows("CALL db.relationshipTypes()")),
        "sentinel": rows("MATCH (s:Sentinel) RETURN properties(s) AS p ORDER BY s.uid"),
        "indexes": sorted(r["name"] for r in rows("SHOW INDEXES YIELD name")),
        "constraints": sorted(r["name"] for r in rows("SHOW CONSTRAINTS YIELD name")),
    }
