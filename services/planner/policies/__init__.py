"""Planning policies: `kg` (the graph's successors, no LLM) and `llm` (the paper's prompt)."""
