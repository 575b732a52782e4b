"""The planner service: next-subtask planning and re-planning over the knowledge service (paper eq. 4)."""
