"""VLN-EventKG services: ingest, knowledge API, planner, agent, and the local Neo4j manager."""
