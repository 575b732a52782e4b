"""A comparable summary of everything that defines the graph (two builds are equal when these are)."""

from __future__ import annotations


def fingerprint(driver) -> dict:
    """Everything that defines the graph, in a comparable form."""
    q = driver.execute_query
    return {
        "labels": {r["l"]: r["n"] for r in q(
            "MATCH (n) WHERE NOT n:Load UNWIND labels(n) AS l RETURN l, count(*) AS n")[0]},
        "rels": {r["t"]: r["n"] for r in q("MATCH ()-[r]->() RETURN type(r) AS t, count(*) AS n")[0]},
        "sequences": sorted((r["t"], r["seq"]) for r in q(
            "MATCH (t:Task)-[s:STEP]->(e) WITH t, s, e ORDER BY s.i "
            "RETURN t.uid AS t, collect(e.uid + '|' + s.text) AS seq")[0]),
        "next": sorted((r["a"], r["b"], r["c"], round(r["p"], 12)) for r in q(
            "MATCH (a)-[r:NEXT]->(b) RETURN a.uid AS a, b.uid AS b, r.count AS c, r.probability AS p")[0]),
        "events": sorted(tuple(r.values()) for r in q(
            "MATCH (e:Event)-[:IS_A]->(c:Concept) RETURN e.uid, e.text, e.norm, e.concept, e.action, e.args, "
            "e.frequency, c.uid, c.key, c.n_events, c.frequency")[0]),
        "tasks": sorted(tuple(r.values()) for r in q(
            "MATCH (t:Task) RETURN t.uid, t.text, t.split, t.source_id, t.scan, t.task_type, t.n_steps")[0]),
        "embedded": q("MATCH (n) WHERE (n:Event OR n:Task) AND n.embedding IS NULL RETURN count(n) AS n")[0][0]["n"],
    }
