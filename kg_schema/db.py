"""Driver construction from settings: one driver per process, verified before use."""

from __future__ import annotations

from typing import Any

import neo4j

from kg_schema.errors import ConfigError, StoreUnavailable
from kg_schema.settings import Neo4jConfig

# Server notifications (e.g. "property key does not exist" on an empty graph) are not errors here.
_QUIET: dict[str, Any] = {"notifications_min_severity": "OFF"}


def _auth(cfg: Neo4jConfig) -> tuple[str, str]:
    if cfg.neo4j_password is None:
        raise ConfigError(
            "EVENTKG_NEO4J_PASSWORD is not set (run `eventkg neo4j install` for a local server, "
            "or export the password of yours)"
        )
    return cfg.neo4j_user, cfg.neo4j_password.get_secret_value()


def open_driver(cfg: Neo4jConfig, verify: bool = True, **options: Any) -> neo4j.Driver:
    driver = neo4j.GraphDatabase.driver(cfg.neo4j_uri, auth=_auth(cfg), **_QUIET, **options)
    if verify:
        try:
            driver.verify_connectivity()
        except (neo4j.exceptions.ServiceUnavailable, OSError) as exc:
            driver.close()
            raise StoreUnavailable(f"Neo4j at {cfg.neo4j_uri} is not reachable: {exc}") from exc
        except neo4j.exceptions.AuthError as exc:
            driver.close()
            raise ConfigError(f"Neo4j at {cfg.neo4j_uri} refused the credentials of {cfg.neo4j_user!r}") from exc
    return driver


def open_async_driver(cfg: Neo4jConfig, **options: Any) -> neo4j.AsyncDriver:
    """Not verified here: a service starts while Neo4j is down and reports it on /readyz."""
    return neo4j.AsyncGraphDatabase.driver(cfg.neo4j_uri, auth=_auth(cfg), **_QUIET, **options)


def run_autocommit(driver: neo4j.Driver, database: str, query: str, **params: object) -> neo4j.ResultSummary:
    """Run in an implicit transaction: needed by `CALL { ... } IN TRANSACTIONS` batches."""
    with driver.session(database=database) as session:
        return session.run(query, params).consume()


def reset_bookmarks(driver: neo4j.Driver, database: str) -> None:
    """Replace the causal-consistency bookmarks `execute_query` collected with the database's current one.

    Needed after the database was replaced underneath the driver (neo4j-admin import): its
    transaction ids restart, and an older bookmark would make every later query wait for a
    transaction that never comes.
    """
    with driver.session(database=database) as session:  # a session of its own: no bookmarks sent
        session.run("RETURN 1").consume()
        current = session.last_bookmarks().raw_values
    manager = driver.execute_query_bookmark_manager
    manager.update_bookmarks(manager.get_bookmarks(), current)
