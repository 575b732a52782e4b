"""What the HTTP services (kg_api, planner) share: the error envelope and its handlers, health models."""
