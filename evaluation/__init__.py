"""Evaluations that drive the services from above (nothing in services/ imports this package)."""
