"""Offline evaluations on real data (ALFRED plans, subtask extraction). Above the services (it drives
them); nothing imports this package."""
