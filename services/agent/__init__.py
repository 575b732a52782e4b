"""The agent side of EventNav: backtracking controller, episode loop, environments, evaluation."""
