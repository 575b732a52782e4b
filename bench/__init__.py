"""Benchmarks: the graph build, retrieval and the planner, each printing its figures against a limit or
a peer measured in the same run. Above the services (it drives them); nothing imports this package."""
