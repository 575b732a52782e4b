// Uniqueness of every node's identity, and the property indexes the loaders and the API look up by.
CREATE CONSTRAINT task_uid IF NOT EXISTS FOR (t:Task) REQUIRE t.uid IS UNIQUE;
CREATE CONSTRAINT event_uid IF NOT EXISTS FOR (e:Event) REQUIRE e.uid IS UNIQUE;
CREATE CONSTRAINT concept_uid IF NOT EXISTS FOR (c:Concept) REQUIRE c.uid IS UNIQUE;
CREATE CONSTRAINT load_uid IF NOT EXISTS FOR (l:Load) REQUIRE l.uid IS UNIQUE;
CREATE INDEX task_dataset_split IF NOT EXISTS FOR (t:Task) ON (t.dataset, t.split);
CREATE INDEX event_dataset IF NOT EXISTS FOR (e:Event) ON (e.dataset);
CREATE INDEX event_text IF NOT EXISTS FOR (e:Event) ON (e.text);
CREATE INDEX concept_key IF NOT EXISTS FOR (c:Concept) ON (c.key);
