"""The graph's contract shared by every service: settings, node models, Cypher, migrations."""
