"""Helpers of the kg_api integration tests: a graph built by the real ingest from a slice of the real
data, the graph's truth read independently of the service (from the STEP relationships, not from NEXT
or the service's queries), and the real app served by uvicorn on a free port."""

from __future__ import annotations

from collections import Counter
from contextlib import AbstractContextManager
from typing import Any

import neo4j

from bench.harness import serve_app_in_thread
from kg_schema.graph import DURATION_CAP, ENDS_KEPT, Dataset
from kg_schema.settings import EmbeddingConfig
from services.ingest.pipeline import ingest
from services.kg_api.app import create_app
from services.kg_api.settings import KgApiSettings
from tests.conftest import DATA_DIR, Neo4jServer, reset_graph

LIMIT = 50  # tasks per dataset: enough for shared events, repeated NEXT pairs and cross-dataset texts


class GraphTruth:
    """What the graph holds, read with plain Cypher from STEP (the recorded sequences)."""

    def __init__(self, driver: neo4j.Driver, database: str) -> None:
        self.driver = driver
        self.database = database

    def rows(self, query: str, **params: Any) -> list[dict[str, Any]]:
        return [r.data() for r in self.driver.execute_query(query, params, database_=self.database)[0]]

    def events(self, dataset: str | None = None) -> list[dict[str, Any]]:
        return self.rows("MATCH (e:Event) WHERE $dataset IS NULL OR e.dataset = $dataset "
                         "RETURN e.uid AS uid, e.text AS text, e.dataset AS dataset, e.embedding AS embedding "
                         "ORDER BY uid", dataset=dataset)

    def successors(self, uid: str) -> list[tuple[str, int]]:
        """(next event uid, count) over consecutive STEPs, by count then uid."""
        rows = self.rows("MATCH (t:Task)-[a:STEP]->(:Event {uid: $uid}) MATCH (t)-[b:STEP]->(n:Event) "
                         "WHERE b.i = a.i + 1 RETURN n.uid AS uid, count(*) AS n ORDER BY n DESC, uid", uid=uid)
        return [(r["uid"], r["n"]) for r in rows]

    def predecessors(self, uid: str) -> list[tuple[str, int]]:
        rows = self.rows("MATCH (t:Task)-[b:STEP]->(:Event {uid: $uid}) MATCH (t)-[a:STEP]->(p:Event) "
                         "WHERE b.i = a.i + 1 RETURN p.uid AS uid, count(*) AS n ORDER BY n DESC, uid", uid=uid)
        return [(r["uid"], r["n"]) for r in rows]

    def out_total(self, uid: str) -> int:
        return sum(n for _, n in self.successors(uid))

    def busiest_events(self, dataset: str, n: int = 3) -> list[dict[str, Any]]:
        """Events with the most distinct successors (the interesting ones for ordering and cutting)."""
        return self.rows("MATCH (t:Task)-[a:STEP]->(e:Event {dataset: $dataset}) MATCH (t)-[b:STEP]->(x) "
                         "WHERE b.i = a.i + 1 WITH e, count(DISTINCT x) AS d ORDER BY d DESC, e.uid LIMIT $n "
                         "RETURN e.uid AS uid, e.text AS text, d", dataset=dataset, n=n)

    def sequence(self, task_uid: str) -> list[tuple[int, str, str]]:
        rows = self.rows("MATCH (:Task {uid: $uid})-[s:STEP]->(e:Event) RETURN s.i AS i, s.text AS text, "
                         "e.uid AS event ORDER BY i", uid=task_uid)
        return [(r["i"], r["text"], r["event"]) for r in rows]

    def tasks(self, dataset: str, n: int = 3) -> list[dict[str, Any]]:
        return self.rows("MATCH (t:Task {dataset: $dataset}) RETURN t.uid AS uid, t.text AS text "
                         "ORDER BY uid LIMIT $n", dataset=dataset, n=n)

    def concept_successors(self, concept_uid: str) -> list[tuple[str, int]]:
        rows = self.rows(
            "MATCH (t:Task)-[a:STEP]->(:Event)-[:IS_A]->(:Concept {uid: $uid}) "
            "MATCH (t)-[b:STEP]->(:Event)-[:IS_A]->(c:Concept) WHERE b.i = a.i + 1 "
            "RETURN c.uid AS uid, count(*) AS n ORDER BY n DESC, uid", uid=concept_uid)
        return [(r["uid"], r["n"]) for r in rows]

    def busiest_concept(self, dataset: str) -> dict[str, Any]:
        return self.rows(
            "MATCH (t:Task)-[a:STEP]->(:Event)-[:IS_A]->(c:Concept {dataset: $dataset}) "
            "MATCH (t)-[b:STEP]->(:Event)-[:IS_A]->(x:Concept) WHERE b.i = a.i + 1 "
            "WITH c, count(DISTINCT x) AS d ORDER BY d DESC, c.uid LIMIT 1 RETURN c.uid AS uid, c.key AS key",
            dataset=dataset)[0]

    def ends(self, uid: str, of: str = "concept") -> dict[str, Any]:
        """ENDS_NEAR recomputed from the STEP relationships of a concept's events (or of one event):
        per name the steps ending there, the most frequent first; the steps' durations."""
        match = ("MATCH (:Concept {uid: $uid})<-[:IS_A]-(:Event)<-[s:STEP]-(:Task)" if of == "concept"
                 else "MATCH (:Event {uid: $uid})<-[s:STEP]-(:Task)")
        steps = self.rows(f"{match} RETURN s.end_objects AS ends, s.n_actions AS n", uid=uid)
        known = [s["ends"] for s in steps if s["ends"] is not None]
        counts = Counter(name for ends in known for name in set(ends))
        top = sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))[:ENDS_KEPT]
        actions = [s["n"] for s in steps if s["n"] is not None]
        durations = Counter(min(n, DURATION_CAP) for n in actions)
        return {"known": len(known), "objects": [(name, n, n / len(known)) for name, n in top],
                "duration_counts": [durations.get(i, 0) for i in range(max(durations, default=-1) + 1)],
                "duration_mean": sum(actions) / len(actions) if actions else None}

    def count(self, query: str) -> int:
        return int(self.rows(query)[0]["n"])


def build_graph(driver: neo4j.Driver, database: str, limit: int = LIMIT,
                datasets: tuple[Dataset, ...] = tuple(Dataset)) -> None:
    """A clean graph (schema kept) loaded by the project's ingest from the real data."""
    reset_graph(driver, database)
    emb = EmbeddingConfig(_env_file=None)  # type: ignore[call-arg]
    ingest(driver, database, DATA_DIR, list(datasets), "train", emb, limit=limit, progress=False)


def app_settings(server: Neo4jServer, **overrides: Any) -> KgApiSettings:
    values: dict[str, Any] = {"neo4j_uri": server.uri, "neo4j_user": server.user, "neo4j_password": server.password,
                              "neo4j_database": server.database, "api_key": None, "cors_origins": [], **overrides}
    return KgApiSettings(_env_file=None, **values)  # type: ignore[call-arg]


def serve(settings: KgApiSettings) -> AbstractContextManager[str]:
    """The real app under uvicorn in a thread on a free port; yields its base URL."""
    # 180 s: the first start loads the embedding model.
    return serve_app_in_thread(create_app(settings), timeout_s=180, what="kg_api")
