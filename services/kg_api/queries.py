"""Every Cypher statement the knowledge service runs: named, parameterised, read-only.

Index names are passed as parameters (chosen from kg_schema.graph by the dataset enum), never
spliced into the text. The statistics every reader shares (label and relationship counts, vector index
states) are in kg_schema.cypher.
"""

from __future__ import annotations

from kg_schema import cypher

_EVENT = "{.uid, .text, .dataset, .action, .args}"
_TASK = "{.uid, .dataset, .split, .source_id, .text, .n_steps}"
_CONCEPT = "{.uid, .dataset, .key, .action, .n_events}"

PING = "RETURN 1 AS ok"


def _ends(node: str) -> str:
    """What `node` (an event or concept, possibly null) ends near: its ENDS_NEAR by count, name
    breaking ties (empty for null)."""
    return f"""CALL ({node}) {{
    MATCH ({node})-[r:ENDS_NEAR]->(o:ObjectClass)
    WITH r, o ORDER BY r.count DESC, o.name
    RETURN collect({{name: o.name, count: r.count, share: r.share}}) AS objects
  }}"""


def _ends_map(node: str, key: str) -> str:
    """The `EndsNear` map of `node` (after `_ends`), null for a null node; `key` its concept's key."""
    return (f"CASE WHEN {node} IS NULL THEN null ELSE {{concept: {key}, known: coalesce({node}.ends_known, 0), "
            f"source: {node}.ends_source, duration_mean: {node}.duration_mean, "
            f"duration_counts: coalesce({node}.duration_counts, []), objects: objects}} END")

VECTOR_INDEXES = cypher.VECTOR_INDEXES

# How the vector index's candidates are ranked. The index scores them on its int8-quantised copy of
# the vectors (Neo4j 5.26 quantises by default), which reorders close neighbours. With $rerank = M > 0
# the best M candidates by that score (at least k) are scored again by exact cosine on their stored
# embeddings (the same [0, 1] scale) and ranked by it. Quantisation only swaps near neighbours, so a
# few suffice: on the full graph re-ranking the best 10 of 150 candidates found what re-ranking all
# 150 did, while reading a stored embedding costs about 25 us a candidate (docs/benchmarks.md,
# "Recall: exact re-ranking"). The candidates are cut by score alone (no property read for each of
# them); the answer's order, by exact score, breaks its ties by uid.
_RERANKED = "CASE WHEN $rerank > 0 THEN vector.similarity.cosine(hit.node.embedding, vector) ELSE hit.score END"
_RESCORED = "CASE WHEN $rerank > 0 THEN vector.similarity.cosine(node.embedding, $vector) ELSE score END"
_KEPT = "CASE WHEN $rerank > {k} THEN $rerank ELSE {k} END"

# $queries: [{i, index, candidates, k, vector, text, successors}]. One round trip for a whole batch.
# A query without a vector is an event's text: the stored embedding of that event is searched with,
# so neither the model nor a separate lookup trip is needed (`searched` is false when no event has
# that text any more; the caller then embeds it).
# The index is asked for `candidates` >= k neighbours and the best k kept: Neo4j's HNSW search explores
# only as many candidates as asked, so asking for k alone misses close matches (even exact ones) at
# small k. Per hit, NEXT successors by count (uid breaks ties, so answers are stable), cut to
# q.successors. With q.ends, each hit's concept's end knowledge too (null otherwise).
RETRIEVE_EVENTS = f"""
UNWIND $queries AS q
CALL (q) {{
  OPTIONAL MATCH (e:Event) WHERE q.vector IS NULL AND e.text = q.text AND e.embedding IS NOT NULL
  WITH head(collect(e.embedding)) AS stored
  RETURN coalesce(q.vector, stored) AS vector
}}
CALL (q, vector) {{
  WITH q, vector WHERE vector IS NOT NULL
  CALL db.index.vector.queryNodes(q.index, q.candidates, vector) YIELD node, score
  WITH q, vector, node, score ORDER BY score DESC
  WITH q, vector, collect({{node: node, score: score}})[..{_KEPT.format(k="q.k")}] AS nearest
  UNWIND nearest AS hit
  WITH q, hit.node AS node, {_RERANKED} AS score
  ORDER BY score DESC, node.uid
  WITH q, collect({{node: node, score: score}})[..q.k] AS top
  UNWIND top AS hit
  WITH q, hit.node AS node, hit.score AS score
  CALL (node) {{
    MATCH (node)-[r:NEXT]->(s:Event)
    WITH r, s ORDER BY r.count DESC, s.uid
    RETURN collect({{event: s {_EVENT}, count: r.count, probability: r.probability}}) AS successors
  }}
  CALL (node, q) {{
    OPTIONAL MATCH (node)-[:IS_A]->(c:Concept) WHERE q.ends
    {_ends("c")}
    RETURN {_ends_map("c", "c.key")} AS ends
  }}
  WITH node, score, successors, ends ORDER BY score DESC, node.uid
  RETURN collect({{event: node {_EVENT}, score: score, successors: successors[..q.successors], ends: ends}}) AS hits
}}
RETURN q.i AS i, vector IS NOT NULL AS searched, hits
"""

# Tasks similar to a coarse instruction, each with its first subtask (STEP i = 0); candidates as above.
_START_HITS = f"""
CALL db.index.vector.queryNodes($index, $candidates, $vector) YIELD node, score
WITH node, score ORDER BY score DESC LIMIT {_KEPT.format(k="$k")}
WITH node, {_RESCORED} AS score
ORDER BY score DESC, node.uid LIMIT $k
CALL (node) {{
  OPTIONAL MATCH (node)-[s:STEP {{i: 0}}]->(e:Event)
  RETURN s, e LIMIT 1
}}
"""
_FIRST = f"CASE WHEN e IS NULL THEN null ELSE {{i: s.i, text: s.text, event: e {_EVENT}}} END AS first"
RETRIEVE_START = f"""{_START_HITS}
RETURN node {_TASK} AS task, score, {_FIRST}
ORDER BY score DESC, task.uid
"""

# The chain of a task: each step with its own subgoal. A graph loaded before steps kept their subgoal
# has none on the STEP: the event's (the most common among its steps) stands in.
_CHAIN = """
  MATCH (t)-[s:STEP]->(e:Event)
  WITH s, e ORDER BY s.i
  RETURN collect({i: s.i, text: s.text, event: e.uid,
                  action: CASE WHEN s.action IS NULL THEN e.action ELSE s.action END,
                  args: CASE WHEN s.action IS NULL THEN e.args ELSE s.args END}) AS chain
"""

# The same, with each similar task's whole chain, task type and scene (the kNN plan transfer).
RETRIEVE_START_CHAINS = f"""{_START_HITS}
CALL (node) {{
  WITH node AS t
  {_CHAIN}
}}
RETURN node {_TASK} AS task, score, node.task_type AS task_type, node.scene AS scene, chain, {_FIRST}
ORDER BY score DESC, task.uid
"""

# One page of a dataset's split, in uid order (uids are `<dataset>:<split>:<source id>`, so the
# prefix selects the split and the uniqueness index serves both the range and the order).
TASK_PAGE = f"""
MATCH (t:Task) WHERE t.uid STARTS WITH $prefix AND t.uid > $after
WITH t ORDER BY t.uid LIMIT $limit
CALL (t) {{
  {_CHAIN}
}}
RETURN t {{.uid, .dataset, .split, .source_id, .text, .n_steps, .scan, .task_type, .scene}} AS task, chain
ORDER BY task.uid
"""

# The same page, light: each task's goal, type, scene and its steps' subgoals only (what a plan model
# counts), in step order, each as [action, arg, ...] (lists decode faster than maps, in the driver and
# the clients); steps without a subgoal (R2R, REVERIE) are left out.
PLAN_PAGE = """
MATCH (t:Task) WHERE t.uid STARTS WITH $prefix AND t.uid > $after
WITH t ORDER BY t.uid LIMIT $limit
CALL (t) {
  MATCH (t)-[s:STEP]->(e:Event)
  WITH s, e ORDER BY s.i
  WITH CASE WHEN s.action IS NULL THEN e.action ELSE s.action END AS action,
       CASE WHEN s.action IS NULL THEN e.args ELSE s.args END AS args
  WHERE action IS NOT NULL
  RETURN collect([action] + coalesce(args, [])) AS plan
}
RETURN t.uid AS uid, t.text AS text, t.task_type AS task_type, t.scene AS scene, plan
ORDER BY uid
"""

# The load that last changed the graph: a running one counts (the graph is changing under it).
LATEST_LOAD = """
MATCH (l:Load) WITH l ORDER BY l.started_at DESC, l.uid LIMIT 1
RETURN l.uid AS uid, l.dataset AS dataset, l.split AS split, l.status AS status,
       toString(l.finished_at) AS finished_at, l.environments AS environments
"""

# Stored embeddings of events whose text equals a query text (index event_text).
STORED_EMBEDDINGS = """
UNWIND $texts AS t
CALL (t) {
  MATCH (e:Event) WHERE e.text = t AND e.embedding IS NOT NULL
  RETURN e.embedding AS embedding LIMIT 1
}
RETURN t AS text, embedding
"""

# The texts of all events that carry an embedding: the service keeps them in memory, so it knows
# without a round trip whether a query can reuse a stored embedding.
EVENT_TEXTS = "MATCH (e:Event) WHERE e.embedding IS NOT NULL RETURN DISTINCT e.text AS text"

EVENT_DETAIL = f"""
MATCH (e:Event {{uid: $uid}})
CALL (e) {{
  MATCH (e)-[r:NEXT]->(s:Event)
  WITH r, s ORDER BY r.count DESC, s.uid LIMIT $limit
  RETURN collect({{event: s {_EVENT}, count: r.count, probability: r.probability}}) AS successors
}}
CALL (e) {{
  MATCH (p:Event)-[r:NEXT]->(e)
  WITH r, p ORDER BY r.count DESC, p.uid LIMIT $limit
  RETURN collect({{event: p {_EVENT}, count: r.count, probability: r.probability}}) AS predecessors
}}
{_ends("e")}
RETURN e {{.uid, .text, .dataset, .action, .args, .norm, .concept, .frequency}} AS event,
       successors, predecessors, {_ends_map("e", "e.concept")} AS ends
"""

TASK_DETAIL = f"""
MATCH (t:Task {{uid: $uid}})
CALL (t) {{
  MATCH (t)-[s:STEP]->(e:Event)
  WITH s, e ORDER BY s.i
  RETURN collect({{i: s.i, text: s.text, event: e {_EVENT}}}) AS steps
}}
RETURN t {{.uid, .dataset, .split, .source_id, .text, .n_steps, .scan, .task_type}} AS task, steps
"""

CONCEPT_NEXT = f"""
MATCH (c:Concept {{uid: $uid}})
CALL (c) {{
  MATCH (c)-[r:NEXT]->(:Concept)
  RETURN coalesce(sum(r.count), 0) AS out_count
}}
CALL (c) {{
  MATCH (c)-[r:NEXT]->(n:Concept)
  WITH r, n ORDER BY r.count DESC, n.uid LIMIT $limit
  RETURN collect({{concept: n {_CONCEPT}, count: r.count, probability: r.probability}}) AS successors
}}
RETURN c {_CONCEPT} AS concept, out_count, successors
"""

CONCEPT_ENDS = f"""
MATCH (c:Concept {{uid: $uid}})
{_ends("c")}
RETURN c {_CONCEPT} AS concept, {_ends_map("c", "c.key")} AS ends
"""


STATS_LOADS = """
MATCH (l:Load)
RETURN l.uid AS uid, l.dataset AS dataset, l.split AS split, l.status AS status, l.model AS model,
       l.counts AS counts, toString(l.finished_at) AS finished_at, l.environments AS environments
ORDER BY finished_at DESC
"""

# Fallback when no Load record has the numbers: mean subtasks per task and D_avg (mean primitive
# actions per subtask, STEP.n_actions), from the graph itself. Scans every STEP: keep it off hot paths.
STATS_STEPS_PER_DATASET = """
MATCH (t:Task) WITH t.dataset AS dataset, avg(t.n_steps) AS mean_steps
CALL (dataset) {
  MATCH (t:Task {dataset: dataset})-[s:STEP]->()
  RETURN avg(s.n_actions) AS d_avg
}
RETURN dataset, mean_steps, d_avg
"""
