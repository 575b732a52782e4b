"""Building the event knowledge graph: dataset readers, subtask extraction, conceptualisation, load."""
