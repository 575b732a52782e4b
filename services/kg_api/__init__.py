"""The knowledge service: top-k similar events and their NEXT successors over REST (docs/architecture.md)."""
