"""Versioned, immutable Cypher migrations (`migrations/V001__name.cypher`, ...).

Each applied file is recorded as a `(:SchemaMigration {version, name, checksum, applied_at})` node;
a file whose checksum no longer matches its record is refused, so applied history never changes.
Files may use `{{embedding_dimension}}`, substituted with the configured model's dimension; the
dimension used is recorded too, and a later run with a model of another dimension is refused.
"""

from __future__ import annotations

import hashlib
import re
import time
from dataclasses import dataclass
from pathlib import Path

import neo4j

from kg_schema import cypher
from kg_schema.errors import MigrationError

_FILE_RE = re.compile(r"^V(\d{3,})__([A-Za-z0-9_]+)\.cypher$")
_PLACEHOLDER = "{{embedding_dimension}}"
_VECTOR_INDEX_RE = re.compile(r"^CREATE\s+VECTOR\s+INDEX\s+`?(\w+)`?", re.IGNORECASE)

_BOOTSTRAP = (
    "CREATE CONSTRAINT schema_migration_version IF NOT EXISTS "
    "FOR (m:SchemaMigration) REQUIRE m.version IS UNIQUE"
)
_APPLIED = "MATCH (m:SchemaMigration) RETURN m.version AS version, m.name AS name, m.checksum AS checksum, " \
    "m.embedding_dimension AS embedding_dimension, m.applied_at AS applied_at ORDER BY m.version"
_RECORD = (
    "MERGE (m:SchemaMigration {version: $version}) "
    "SET m.name = $name, m.checksum = $checksum, m.embedding_dimension = $dimension, "
    "m.applied_at = datetime()"
)


@dataclass(frozen=True)
class MigrationFile:
    version: int
    name: str
    path: Path

    @property
    def text(self) -> str:
        return self.path.read_text(encoding="utf-8")

    @property
    def checksum(self) -> str:
        return hashlib.sha256(self.text.encode("utf-8")).hexdigest()

    def statements(self, dimension: int) -> list[str]:
        body = "\n".join(line for line in self.text.splitlines() if not line.lstrip().startswith("//"))
        body = body.replace(_PLACEHOLDER, str(int(dimension)))
        return [s.strip() for s in body.split(";") if s.strip()]


@dataclass(frozen=True)
class MigrationStatus:
    version: int
    name: str
    state: str  # applied | pending | changed
    applied_at: str | None = None


def discover(directory: Path) -> list[MigrationFile]:
    if not directory.is_dir():
        raise MigrationError(f"migrations folder not found: {directory}")
    files = []
    for path in sorted(directory.iterdir()):
        if path.suffix != ".cypher":
            continue
        match = _FILE_RE.match(path.name)
        if not match:
            raise MigrationError(f"{path.name}: migration files are named V<number>__<name>.cypher")
        files.append(MigrationFile(int(match.group(1)), match.group(2), path))
    versions = [f.version for f in files]
    if len(set(versions)) != len(versions):
        raise MigrationError(f"two migration files share a version in {directory}")
    return sorted(files, key=lambda f: f.version)


class Migrator:
    def __init__(self, driver: neo4j.Driver, database: str, directory: Path, dimension: int):
        self.driver = driver
        self.database = database
        self.directory = directory
        self.dimension = dimension

    def _run(self, query: str, **params: object) -> list[dict]:
        records, _, _ = self.driver.execute_query(query, params, database_=self.database)
        return [r.data() for r in records]

    def _applied(self) -> dict[int, dict]:
        return {r["version"]: r for r in self._run(_APPLIED)}

    def status(self) -> list[MigrationStatus]:
        applied = self._applied()
        out = []
        for f in discover(self.directory):
            rec = applied.get(f.version)
            if rec is None:
                out.append(MigrationStatus(f.version, f.name, "pending"))
            else:
                state = "applied" if rec["checksum"] == f.checksum else "changed"
                out.append(MigrationStatus(f.version, f.name, state, str(rec["applied_at"])))
        return out

    def _check_history(self, files: list[MigrationFile], applied: dict[int, dict]) -> None:
        by_version = {f.version: f for f in files}
        for version, rec in applied.items():
            f = by_version.get(version)
            if f is None:
                raise MigrationError(f"migration V{version:03d}__{rec['name']} is applied but its file is gone")
            if rec["checksum"] != f.checksum:
                raise MigrationError(
                    f"{f.path.name} was changed after it was applied (checksum {rec['checksum'][:12]} "
                    f"recorded, {f.checksum[:12]} now): add a new migration instead of editing it"
                )
            used = rec.get("embedding_dimension")
            if used is not None and _PLACEHOLDER in f.text and int(used) != self.dimension:
                raise MigrationError(
                    f"{f.path.name} was applied for embedding dimension {used}, but the configured model "
                    f"gives {self.dimension}: use a fresh database for another model"
                )

    def migrate(self, timeout: float = 300.0) -> list[MigrationFile]:
        """Apply pending migrations in order; returns those applied now. Waits for vector indexes
        (failing after `timeout` seconds without population progress)."""
        self._run(_BOOTSTRAP)
        files = discover(self.directory)
        applied = self._applied()
        self._check_history(files, applied)
        done = []
        for f in files:
            if f.version in applied:
                continue
            for statement in f.statements(self.dimension):
                try:
                    self._run(statement)
                except neo4j.exceptions.Neo4jError as exc:
                    raise MigrationError(f"{f.path.name}: {exc.message} in: {statement[:120]}") from exc
            self._run(_RECORD, version=f.version, name=f.name, checksum=f.checksum, dimension=self.dimension)
            done.append(f)
        self.wait_online(timeout)
        return done

    def rebuild_vector_indexes(self, timeout: float = 600.0) -> list[str]:
        """Drop and recreate every vector index the applied migrations define; returns their names.

        Indexes grown by many write transactions end up in many Lucene segments, each searched apart;
        recreated, each is populated into few segments (see the local server's population buffer).
        """
        files = discover(self.directory)
        applied = self._applied()
        self._check_history(files, applied)
        names = []
        for f in files:
            if f.version not in applied:
                continue
            for statement in f.statements(self.dimension):
                match = _VECTOR_INDEX_RE.match(statement)
                if match is None:
                    continue
                # Index names come from our own migration files (checked against their checksums).
                self._run(f"DROP INDEX `{match.group(1)}` IF EXISTS")
                self._run(statement)
                names.append(match.group(1))
        self.wait_online(timeout)
        return names

    def index_states(self) -> list[dict]:
        return [{"name": r["name"], "state": r["state"], "dimension": r["dimension"]}
                for r in self._run(cypher.VECTOR_INDEXES)]

    def wait_online(self, timeout: float, poll_s: float = 0.2) -> None:
        """Until every vector index is ONLINE, for as long as their population advances: `timeout` is
        the longest wait without progress, not a limit on the whole (a big graph on a busy machine
        took longer than 300 s to populate, and failed a build that was getting there)."""
        last_progress, stalled_since = -1.0, _clock()
        while True:
            rows = self._run(cypher.VECTOR_INDEX_POPULATION)
            failed = [r["name"] for r in rows if r["state"] == "FAILED"]
            if failed:
                raise MigrationError(f"vector indexes failed: {', '.join(failed)}")
            if all(r["state"] == "ONLINE" for r in rows):
                return
            progress = sum(float(r["percent"] or 0.0) for r in rows)
            now = _clock()
            if progress > last_progress:
                last_progress, stalled_since = progress, now
            elif now - stalled_since > timeout:
                waiting = [f"{r['name']}={r['state']} {float(r['percent'] or 0.0):.0f}%" for r in rows
                           if r["state"] != "ONLINE"]
                raise MigrationError(f"vector indexes not ONLINE and no population progress for {timeout:.0f}s: "
                                     f"{', '.join(waiting)}")
            _sleep(poll_s)


# Seams for the wait's tests (a scripted clock instead of minutes of real waiting).
_clock = time.monotonic
_sleep = time.sleep
