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
        "step_ends": sorted((r["t"], r["i"], r["ends"], r["n"]) for r in q(
            "MATCH (t:Task)-[s:STEP]->() RETURN t.uid AS t, s.i AS i, s.end_objects AS ends, s.n_actions AS n")[0]),
        "ends_near": sorted((r["a"], r["o"], r["c"], round(r["s"], 12)) for r in q(
            "MATCH (a)-[r:ENDS_NEAR]->(o:ObjectClass) RETURN a.uid AS a, o.name AS o, r.count AS c, "
            "r.share AS s")[0]),
        "durations": sorted((r["u"], r["k"], r["src"], r["d"], round(r["m"], 12) if r["m"] is not None else None)
                            for r in q("MATCH (n) WHERE n:Event OR n:Concept RETURN n.uid AS u, n.ends_known AS k, "
                                       "n.ends_source AS src, n.duration_counts AS d, n.duration_mean AS m")[0]),
        "embedded": q("MATCH (n) WHERE (n:Event OR n:Task) AND n.embedding IS NULL RETURN count(n) AS n")[0][0]["n"],
    }
