"""Shared fixtures: one real Neo4j per test session, a clean graph with the schema for each test.

Where the server comes from, in order: `NEO4J_URI` (+ `NEO4J_USER`, `NEO4J_PASSWORD`) when set; a
testcontainers `neo4j:5.26-community` when a Docker engine answers; else the project's local
Neo4j jars (`eventkg neo4j install`) started on free ports with a throw-away home.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import neo4j
import pytest

from kg_schema.db import run_autocommit
from kg_schema.errors import MigrationError
from kg_schema.migrations import Migrator
from kg_schema.paths import MIGRATIONS_DIR, PROJECT_ROOT
from kg_schema.settings import Neo4jConfig

EMBEDDING_DIM = 384  # all-MiniLM-L6-v2, the default model
DATA_DIR = Path(os.environ.get("EVENTKG_TEST_DATA", PROJECT_ROOT.parent / "shared" / "data"))
TEST_PASSWORD = "eventkg-test-password"


@dataclass
class Neo4jServer:
    uri: str
    user: str
    password: str
    database: str = "neo4j"
    local: object | None = None  # the LocalNeo4j when this session started one

    def config(self) -> Neo4jConfig:
        return Neo4jConfig(neo4j_uri=self.uri, neo4j_user=self.user, neo4j_password=self.password,  # type: ignore[arg-type]
                           neo4j_database=self.database)

    def env(self) -> dict[str, str]:
        """Environment for subprocesses (CLI, services) that must use this server."""
        return {**os.environ, "EVENTKG_NEO4J_URI": self.uri, "EVENTKG_NEO4J_USER": self.user,
                "EVENTKG_NEO4J_PASSWORD": self.password, "EVENTKG_NEO4J_DATABASE": self.database}


def _docker_answers() -> bool:
    if shutil.which("docker") is None:
        return False
    try:
        return subprocess.run(["docker", "info"], capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


@pytest.fixture(scope="session")
def neo4j_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Neo4jServer]:
    if os.environ.get("NEO4J_URI"):
        yield Neo4jServer(os.environ["NEO4J_URI"], os.environ.get("NEO4J_USER", "neo4j"),
                          os.environ.get("NEO4J_PASSWORD", ""), os.environ.get("NEO4J_DATABASE", "neo4j"))
        return
    if _docker_answers():
        from testcontainers.neo4j import Neo4jContainer

        with Neo4jContainer("neo4j:5.26-community", password=TEST_PASSWORD) as container:
            yield Neo4jServer(container.get_connection_url(), "neo4j", TEST_PASSWORD)
        return
    from services.neo4j_local.server import LocalNeo4j, free_port

    lib = PROJECT_ROOT / ".neo4j" / "lib"
    if not any(lib.glob("neo4j-server-*.jar")):
        pytest.fail("no Neo4j for the integration tests: set NEO4J_URI, run a Docker engine, "
                    "or install the local jars with `eventkg neo4j install`")
    server = LocalNeo4j(home=tmp_path_factory.mktemp("neo4j-home"), lib_dir=lib, bolt_port=free_port(),
                        http_port=free_port(), heap="1g", pagecache="512m")
    server.set_initial_password(TEST_PASSWORD)
    server.start(timeout=180)
    try:
        yield Neo4jServer(server.bolt_uri, "neo4j", TEST_PASSWORD, local=server)
    finally:
        server.stop()


@pytest.fixture(scope="session")
def session_driver(neo4j_server: Neo4jServer) -> Iterator[neo4j.Driver]:
    driver = neo4j.GraphDatabase.driver(neo4j_server.uri, auth=(neo4j_server.user, neo4j_server.password),
                                        notifications_min_severity="OFF")
    driver.verify_connectivity()
    yield driver
    driver.close()


def wipe(driver: neo4j.Driver, database: str = "neo4j", schema: bool = False) -> None:
    """Delete every node; with schema=True also every constraint and index (a pristine database)."""
    run_autocommit(driver, database, "MATCH (n) CALL (n) { DETACH DELETE n } IN TRANSACTIONS OF 10000 ROWS")
    if schema:
        for name in [r["name"] for r in driver.execute_query("SHOW CONSTRAINTS YIELD name", database_=database)[0]]:
            driver.execute_query(f"DROP CONSTRAINT `{name}` IF EXISTS", database_=database)
        rows = driver.execute_query("SHOW INDEXES YIELD name, type WHERE type <> 'LOOKUP'", database_=database)[0]
        for name in [r["name"] for r in rows]:
            driver.execute_query(f"DROP INDEX `{name}` IF EXISTS", database_=database)


@pytest.fixture
def empty_db(session_driver: neo4j.Driver, neo4j_server: Neo4jServer) -> neo4j.Driver:
    """A database with no data and no schema (for migration tests)."""
    wipe(session_driver, neo4j_server.database, schema=True)
    return session_driver


def reset_graph(driver: neo4j.Driver, database: str = "neo4j") -> None:
    """No data, the schema applied. The schema and its migration records are kept, so they are not
    rebuilt for every test; a doctored history left by a migration test is wiped and rebuilt."""
    run_autocommit(driver, database,
                   "MATCH (n) WHERE NOT n:SchemaMigration CALL (n) { DETACH DELETE n } IN TRANSACTIONS OF 10000 ROWS")
    migrator = Migrator(driver, database, MIGRATIONS_DIR, EMBEDDING_DIM)
    try:
        migrator.migrate(timeout=120)
    except MigrationError:
        wipe(driver, database, schema=True)
        migrator.migrate(timeout=120)


@pytest.fixture
def graph_db(session_driver: neo4j.Driver, neo4j_server: Neo4jServer) -> neo4j.Driver:
    """A clean graph with the schema applied (data deleted; constraints and indexes kept)."""
    reset_graph(session_driver, neo4j_server.database)
    return session_driver


# --- CI guard: the suite must not pass while its real-Neo4j tests were skipped or absent. ---

def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--require-integration", action="store_true",
                     help="fail the run when no integration test ran or any was skipped")


_integration = {"passed": 0, "failed": 0, "skipped": 0}


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if "integration" not in report.keywords:
        return
    if report.skipped:
        _integration["skipped"] += 1
    elif report.when == "call":
        _integration["passed" if report.passed else "failed"] += 1


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if not session.config.getoption("--require-integration", default=False):
        return
    ran = _integration["passed"] + _integration["failed"]
    if ran == 0 or _integration["skipped"]:
        session.config.get_terminal_writer().line(
            f"--require-integration: {ran} integration tests ran, {_integration['skipped']} skipped", red=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
