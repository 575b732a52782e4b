"""The migrator's wait for vector indexes: it keeps waiting while population advances, and fails
only after `timeout` seconds without progress (a scripted clock: no real waiting)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from kg_schema import cypher, migrations
from kg_schema.errors import MigrationError


class ScriptedMigrator(migrations.Migrator):
    """Answers the population query from a script, one row list per poll (the last one repeats)."""

    def __init__(self, script: list[list[tuple[str, float]]]) -> None:
        super().__init__(driver=None, database="neo4j", directory=Path("."), dimension=384)  # type: ignore[arg-type]
        self.script = script
        self.polls = 0

    def _run(self, query: str, **params: object) -> list[dict[str, Any]]:
        assert query == cypher.VECTOR_INDEX_POPULATION
        rows = self.script[min(self.polls, len(self.script) - 1)]
        self.polls += 1
        return [{"name": name, "state": "ONLINE" if pct >= 100 else "POPULATING" if pct >= 0 else "FAILED",
                 "percent": max(pct, 0.0)} for name, pct in rows]


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> list[float]:
    now = [0.0]
    monkeypatch.setattr(migrations, "_clock", lambda: now[0])
    monkeypatch.setattr(migrations, "_sleep", lambda s: now.__setitem__(0, now[0] + 100.0))  # 100 s a poll
    return now


def test_a_slow_population_that_advances_is_waited_for_past_the_timeout(clock: list[float]) -> None:
    # 10% per 100 s poll on one index: ONLINE after 1,000 s, far beyond the 300 s timeout.
    script = [[("event_embedding", 10.0 * i), ("task_embedding", 100.0)] for i in range(1, 11)]
    m = ScriptedMigrator(script)
    m.wait_online(timeout=300.0)
    assert m.polls == 10 and clock[0] == 900.0


def test_a_population_that_stops_advancing_fails_after_the_timeout_naming_the_index(clock: list[float]) -> None:
    script = [[("event_embedding", 20.0)], [("event_embedding", 40.0)], [("event_embedding", 40.0)]]
    m = ScriptedMigrator(script)
    with pytest.raises(MigrationError, match=r"no population progress for 300s: event_embedding=POPULATING 40%"):
        m.wait_online(timeout=300.0)
    # progress stopped at the second poll (t=100 s); 300 s without progress ends the wait at t > 400 s
    assert clock[0] == 500.0


def test_a_failed_index_fails_at_once(clock: list[float]) -> None:
    m = ScriptedMigrator([[("event_embedding", 50.0), ("task_embedding", -1.0)]])
    with pytest.raises(MigrationError, match="vector indexes failed: task_embedding"):
        m.wait_online(timeout=300.0)
    assert m.polls == 1
