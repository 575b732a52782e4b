"""From-scratch builds by neo4j-admin import: the same graph as the Cypher load, resumable, guarded.

These need a server the test may stop and start, so they run their own LocalNeo4j (the project's
jars, a throw-away home, free ports) beside the session's server.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import neo4j
import pytest

from kg_schema.db import run_autocommit
from kg_schema.errors import BadInput
from kg_schema.graph import Dataset, vector_index_names
from kg_schema.paths import PROJECT_ROOT
from kg_schema.settings import EmbeddingConfig
from services.ingest import bulk_import
from services.ingest.pipeline import IMPORT_PHASES, ingest
from services.neo4j_local.server import LocalNeo4j, free_port
from tests.conftest import DATA_DIR, TEST_PASSWORD
from tests.integration.ingest.graph_fingerprint import fingerprint

pytestmark = pytest.mark.integration
EMB = EmbeddingConfig(_env_file=None)  # type: ignore[call-arg]
LIMIT = 40
CLI_ARGS = ("--datasets", "alfred,r2r,reverie", "--limit", str(LIMIT), "--quiet")


@pytest.fixture(scope="module")
def own_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LocalNeo4j]:
    lib = PROJECT_ROOT / ".neo4j" / "lib"
    if not any(lib.glob("neo4j-server-*.jar")):
        pytest.fail("the import tests need the local Neo4j jars: run `eventkg neo4j install`")
    home = tmp_path_factory.mktemp("import-home")
    (home / "lib").symlink_to(lib)  # where the CLI's own LocalNeo4j (EVENTKG_NEO4J_HOME) looks for the jars
    server = LocalNeo4j(home=home, lib_dir=home / "lib", bolt_port=free_port(), http_port=free_port(),
                        heap="1g", pagecache="512m")
    server.set_initial_password(TEST_PASSWORD)
    server.start(timeout=180)
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture
def own_driver(own_server: LocalNeo4j) -> Iterator[neo4j.Driver]:
    own_server.start(timeout=180)  # a test may have left it stopped
    driver = neo4j.GraphDatabase.driver(own_server.bolt_uri, auth=("neo4j", TEST_PASSWORD),
                                        notifications_min_severity="OFF")
    _empty(driver)
    bulk_import.marker_path(own_server).unlink(missing_ok=True)
    yield driver
    driver.close()


def _empty(driver: neo4j.Driver) -> None:
    run_autocommit(driver, "neo4j", "MATCH (n) CALL (n) { DETACH DELETE n } IN TRANSACTIONS OF 10000 ROWS")


def _env(server: LocalNeo4j) -> dict[str, str]:
    """The CLI pointed at `server` both as its Bolt URI and as the locally managed Neo4j."""
    return {**os.environ, "EVENTKG_NEO4J_URI": server.bolt_uri, "EVENTKG_NEO4J_USER": "neo4j",
            "EVENTKG_NEO4J_PASSWORD": TEST_PASSWORD, "EVENTKG_NEO4J_HOME": str(server.home),
            "EVENTKG_NEO4J_BOLT_PORT": str(server.bolt_port), "EVENTKG_NEO4J_HTTP_PORT": str(server.http_port),
            "EVENTKG_NEO4J_HEAP": "1g", "EVENTKG_NEO4J_PAGECACHE": "512m"}


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "cli", "ingest", "--data", str(DATA_DIR), *args]


def _vector_indexes(driver: neo4j.Driver) -> dict[str, str]:
    rows = driver.execute_query("SHOW INDEXES YIELD name, type, state WHERE type = 'VECTOR' RETURN name, state")[0]
    return {r["name"]: r["state"] for r in rows}


def test_import_builds_the_graph_the_cypher_load_builds(graph_db, own_server, own_driver):
    by_cypher = ingest(graph_db, "neo4j", DATA_DIR, list(Dataset), "train", EMB, limit=LIMIT, progress=False)
    assert by_cypher.method == "cypher"
    by_import = ingest(own_driver, "neo4j", DATA_DIR, list(Dataset), "train", EMB, limit=LIMIT, progress=False,
                       method="auto", server=own_server)
    assert by_import.method == "import"
    assert set(by_import.seconds) >= {"read_extract", "embed", "load", "total", *IMPORT_PHASES}
    assert fingerprint(own_driver) == fingerprint(graph_db)
    assert [(s.dataset, s.written) for s in by_import.datasets] == [(s.dataset, s.written) for s in by_cypher.datasets]
    assert _vector_indexes(own_driver) == dict.fromkeys(vector_index_names(), "ONLINE")
    loads = own_driver.execute_query("MATCH (l:Load) RETURN l.dataset AS d, l.method AS m, l.status AS s")[0]
    assert sorted((r["d"], r["m"], r["s"]) for r in loads) == [(d.value, "import", "complete") for d in Dataset]
    assert not bulk_import.interrupted(own_server)

    # The imported graph answers vector search, with stored float32 embeddings.
    [hit] = own_driver.execute_query(
        "MATCH (e:Event) WITH e LIMIT 1 CALL db.index.vector.queryNodes('event_embedding', 1, e.embedding) "
        "YIELD node, score RETURN node.uid = e.uid AS same, score")[0]
    assert hit["same"] and hit["score"] > 0.999

    # A graph that holds data is never replaced: auto falls back to Cypher (nothing new to write) ...
    again = ingest(own_driver, "neo4j", DATA_DIR, list(Dataset), "train", EMB, limit=LIMIT, progress=False,
                   method="auto", server=own_server)
    assert again.method == "cypher" and all(s.tasks_written == 0 for s in again.datasets)
    assert fingerprint(own_driver) == fingerprint(graph_db)
    # ... and an explicit import is refused with the reason.
    with pytest.raises(BadInput, match="already holds"):
        ingest(own_driver, "neo4j", DATA_DIR, [Dataset.REVERIE], "train", EMB, limit=5, progress=False,
               method="import", server=own_server)


def test_import_needs_the_local_server(graph_db):
    with pytest.raises(BadInput, match="locally managed"):
        ingest(graph_db, "neo4j", DATA_DIR, [Dataset.REVERIE], "train", EMB, limit=5, progress=False,
               method="import", server=None)


def test_killed_import_resumes_to_the_clean_graph(graph_db, own_server, own_driver):
    ingest(graph_db, "neo4j", DATA_DIR, list(Dataset), "train", EMB, limit=LIMIT, progress=False)
    clean = fingerprint(graph_db)
    env = _env(own_server)
    proc = subprocess.Popen(_cli(*CLI_ARGS), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    marker = bulk_import.marker_path(own_server)
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None and not marker.exists():
            time.sleep(0.02)
        assert marker.exists(), f"the import never started: {proc.stderr.read() if proc.stderr else ''}"
        time.sleep(1.0)  # into the stop / import
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert bulk_import.interrupted(own_server)

    resumed = subprocess.run(_cli(*CLI_ARGS), env=env, capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    assert "cut short" in resumed.stderr
    assert "by import" in resumed.stdout
    assert not bulk_import.interrupted(own_server)
    assert fingerprint(own_driver) == clean
    assert _vector_indexes(own_driver) == dict.fromkeys(vector_index_names(), "ONLINE")


def test_cli_import_refuses_a_foreign_server(neo4j_server, tmp_path: Path):
    """--method import against a server that is not the locally managed one: a clear error, no stack trace."""
    env = {**neo4j_server.env(), "EVENTKG_NEO4J_HOME": str(tmp_path / "not-this-one")}
    proc = subprocess.run(_cli("--datasets", "reverie", "--limit", "3", "--method", "import", "--quiet"),
                          env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert "locally managed" in proc.stderr and "Traceback" not in proc.stderr
