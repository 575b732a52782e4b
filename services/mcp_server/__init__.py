"""The MCP tool server: the knowledge service and the planner as tools an LLM agent can call.

An agent-side client like the others: it reaches kg_api and the planner over HTTP only."""
