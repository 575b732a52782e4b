"""The Cypher that writes and summarises the graph, as named parameterised constants.

Per-dataset statements differ only in the dataset label; they are generated from the `Dataset` enum
(never from input), one constant per dataset.
"""

from __future__ import annotations

from kg_schema.graph import Dataset, event_label, task_label


def _per_dataset(template: str) -> dict[Dataset, str]:
    return {d: template.replace("{EVENT}", event_label(d)).replace("{TASK}", task_label(d)) for d in Dataset}


# --- ingest ---

EXISTING_EVENTS = (
    "MATCH (e:Event {dataset: $dataset}) WHERE e.embedding IS NOT NULL RETURN e.uid AS uid, e.text AS text"
)
# Whether the graph holds any data (label counts come from the count store: instant).
GRAPH_NODES = "RETURN COUNT { (:Event) } + COUNT { (:Task) } AS n"
EXISTING_TASKS = (
    "MATCH (t:Task {dataset: $dataset, split: $split}) WHERE t.embedding IS NOT NULL RETURN t.uid AS uid"
)

# Events and their concepts. A concept that changed since an earlier load replaces the old IS_A.
UPSERT_EVENTS = _per_dataset("""
UNWIND $rows AS row
MERGE (e:Event {uid: row.uid})
SET e:{EVENT}, e.dataset = row.dataset, e.norm = row.norm, e.text = row.text, e.concept = row.concept,
    e.action = row.action, e.args = row.args
FOREACH (_ IN CASE WHEN row.embedding IS NULL THEN [] ELSE [1] END | SET e.embedding = row.embedding)
MERGE (c:Concept {uid: row.concept_uid})
  ON CREATE SET c.dataset = row.dataset, c.key = row.concept, c.action = row.action
MERGE (e)-[:IS_A]->(c)
WITH e, row
OPTIONAL MATCH (e)-[old:IS_A]->(o:Concept) WHERE o.uid <> row.concept_uid
DELETE old
""")

# A task and all its steps in one transaction, so no task is ever half-written.
CREATE_TASKS = _per_dataset("""
UNWIND $rows AS row
MERGE (t:Task {uid: row.uid})
  ON CREATE SET t:{TASK}, t += row.props, t.embedding = row.embedding
WITH t, row
WHERE NOT EXISTS { (t)-[:STEP]->() }
UNWIND row.steps AS s
MATCH (e:Event {uid: s.event_uid})
CREATE (t)-[:STEP {i: s.i, text: s.text, n_actions: s.n_actions, action: s.action, args: s.args,
                  end_objects: s.end_objects}]->(e)
""")
# Tasks written before steps carried their end objects: the steps that lack them.
TASKS_WITHOUT_STEP_ENDS = (
    "MATCH (t:Task {dataset: $dataset, split: $split})-[s:STEP]->() WHERE s.end_objects IS NULL "
    "RETURN DISTINCT t.uid AS uid"
)
SET_STEP_ENDS = """
UNWIND $rows AS row
MATCH (:Task {uid: row.uid})-[s:STEP]->()
WHERE s.end_objects IS NULL AND s.i < size(row.ends) AND row.ends[s.i] IS NOT NULL
SET s.end_objects = row.ends[s.i]
"""

STEP_SEQUENCES = _per_dataset("""
MATCH (t:{TASK})-[s:STEP]->(e:Event)
RETURN t.uid AS task, s.i AS i, e.uid AS event, e.concept AS concept
""")

STEP_ENDS = _per_dataset("""
MATCH (:{TASK})-[s:STEP]->(e:Event)
RETURN e.uid AS event, e.concept AS concept, s.n_actions AS n_actions, s.end_objects AS end_objects
""")
DELETE_EVENT_ENDS = _per_dataset(
    "MATCH (:{EVENT})-[r:ENDS_NEAR]->() CALL (r) { DELETE r } IN TRANSACTIONS OF 50000 ROWS"
)
DELETE_CONCEPT_ENDS = (
    "MATCH (:Concept {dataset: $dataset})-[r:ENDS_NEAR]->() CALL (r) { DELETE r } IN TRANSACTIONS OF 50000 ROWS"
)
MERGE_OBJECT_CLASSES = "UNWIND $names AS name MERGE (:ObjectClass {name: name})"
# The same for events and concepts (`{NODE}`: the label, a constant here, never input).
_CREATE_ENDS = """
UNWIND $rows AS row
MATCH (a:{NODE} {uid: row.a}), (o:ObjectClass {name: row.name})
CREATE (a)-[:ENDS_NEAR {count: row.count, share: row.share}]->(o)
"""
_SET_END_STATS = """
UNWIND $rows AS row MATCH (n:{NODE} {uid: row.uid})
SET n.ends_known = row.known, n.ends_source = row.source, n.duration_counts = row.duration_counts,
    n.duration_mean = row.duration_mean
"""
CREATE_EVENT_ENDS, CREATE_CONCEPT_ENDS = (_CREATE_ENDS.replace("{NODE}", n) for n in ("Event", "Concept"))
SET_EVENT_END_STATS, SET_CONCEPT_END_STATS = (_SET_END_STATS.replace("{NODE}", n) for n in ("Event", "Concept"))
DELETE_ORPHAN_OBJECT_CLASSES = "MATCH (o:ObjectClass) WHERE NOT EXISTS { ()-[:ENDS_NEAR]->(o) } DELETE o"

DELETE_EVENT_NEXT = _per_dataset(
    "MATCH (:{EVENT})-[r:NEXT]->() CALL (r) { DELETE r } IN TRANSACTIONS OF 50000 ROWS"
)
DELETE_CONCEPT_NEXT = (
    "MATCH (:Concept {dataset: $dataset})-[r:NEXT]->() CALL (r) { DELETE r } IN TRANSACTIONS OF 50000 ROWS"
)
CREATE_EVENT_NEXT = """
UNWIND $rows AS row
MATCH (a:Event {uid: row.a}), (b:Event {uid: row.b})
CREATE (a)-[:NEXT {count: row.count, probability: row.probability}]->(b)
"""
CREATE_CONCEPT_NEXT = """
UNWIND $rows AS row
MATCH (a:Concept {uid: row.a}), (b:Concept {uid: row.b})
CREATE (a)-[:NEXT {count: row.count, probability: row.probability}]->(b)
"""
SET_EVENT_FREQUENCY = "UNWIND $rows AS row MATCH (e:Event {uid: row.uid}) SET e.frequency = row.n"
SET_CONCEPT_COUNTS = (
    "UNWIND $rows AS row MATCH (c:Concept {uid: row.uid}) SET c.n_events = row.events, c.frequency = row.n"
)
# Concepts left without events by a changed conceptualisation.
DELETE_ORPHAN_CONCEPTS = (
    "MATCH (c:Concept {dataset: $dataset}) WHERE NOT EXISTS { (:Event)-[:IS_A]->(c) } DETACH DELETE c"
)

START_LOAD = """
CREATE (l:Load {uid: $uid, dataset: $dataset, split: $split, files: $files, model: $model, method: $method,
                environments: $environments, started_at: datetime(), status: 'running'})
"""
FINISH_LOAD = """
MATCH (l:Load {uid: $uid})
SET l.status = $status, l.counts = $counts, l.finished_at = datetime(), l.duration_s = $duration_s
"""

# --- statistics ---

def _label_counts() -> str:
    labels = ["Task", "Event", "Concept", "ObjectClass", "Load"]
    for d in Dataset:
        labels += [task_label(d), event_label(d)]
    parts = [f"MATCH (n:{label}) RETURN '{label}' AS name, count(n) AS n" for label in labels]
    return "\nUNION ALL\n".join(parts)


# Count-store-backed: each part is a single-label (or single-type) count, answered without a scan.
LABEL_COUNTS = _label_counts()

# NEXT joins events and joins concepts: counted apart (one-sided label counts use the count store).
RELATIONSHIP_COUNTS = """
MATCH ()-[r:STEP]->() RETURN 'STEP' AS name, count(r) AS n
UNION ALL MATCH (:Event)-[r:NEXT]->() RETURN 'NEXT_EVENT' AS name, count(r) AS n
UNION ALL MATCH (:Concept)-[r:NEXT]->() RETURN 'NEXT_CONCEPT' AS name, count(r) AS n
UNION ALL MATCH ()-[r:IS_A]->() RETURN 'IS_A' AS name, count(r) AS n
UNION ALL MATCH ()-[r:ENDS_NEAR]->() RETURN 'ENDS_NEAR' AS name, count(r) AS n
"""

DATASET_STATS = """
MATCH (t:Task) WITH t.dataset AS dataset, count(t) AS tasks
CALL (dataset) {
  MATCH (e:Event {dataset: dataset}) RETURN count(e) AS events
}
CALL (dataset) {
  MATCH (c:Concept {dataset: dataset}) RETURN count(c) AS concepts
}
CALL (dataset) {
  MATCH (:Task {dataset: dataset})-[s:STEP]->()
  RETURN count(s) AS subtasks, avg(s.n_actions) AS d_avg
}
RETURN dataset, tasks, events, concepts, subtasks, d_avg ORDER BY dataset
"""
VECTOR_INDEXES = """
SHOW INDEXES YIELD name, type, state, labelsOrTypes, properties, options WHERE type = 'VECTOR'
RETURN name, state, labelsOrTypes AS labels, properties, options.indexConfig.`vector.dimensions` AS dimension
ORDER BY name
"""
# The migrator's wait: how far each vector index's population has got (0-100).
VECTOR_INDEX_POPULATION = """
SHOW INDEXES YIELD name, type, state, populationPercent WHERE type = 'VECTOR'
RETURN name, state, populationPercent AS percent ORDER BY name
"""
LATEST_LOADS = """
MATCH (l:Load) WITH l ORDER BY l.started_at DESC
RETURN l.uid AS uid, l.dataset AS dataset, l.split AS split, l.status AS status, l.model AS model,
       l.counts AS counts, l.duration_s AS duration_s, toString(l.started_at) AS started_at
LIMIT $limit
"""
