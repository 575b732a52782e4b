"""ORACLE ablation for backtracking: the action model's own moves and S, with R replaced by the truth.

`OracleR` wraps an action model: every choice is the model's, except that after a move its R is
`HIGH` when the move brings the agent closer (shortest-path distance on the scan's graph) to the
episode's goal, the gold path's end (the same "closer" the backtracking audit measures), and `LOW`
when it does not. The backtracking rule then fires exactly on the wrong turns, so the gain of a rule
with it bounds what any R could give that rule, the retry and this policy: whether R's reading or
the retry is what limits backtracking (docs/experiments.md). It reads the goal, so it is
an evaluation tool only, never an agent.

`flip` F > 0 makes it a noisy oracle: each reading is turned over (HIGH for LOW and back) with
probability F, drawn from the episode, the move and `seed` (the same run gives the same readings).
Its AUC for "closer" is then 1 - F, so a sweep of F says what a learned R must reach for a gain.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from services.agent.action_model import ActionChoice, ActionModel, StepRecord
from services.agent.environments.mp3d_graph import Mp3dGraphEnvironment, NavObservation

HIGH = 0.9   # above any threshold x the rule takes, and constant, so R never "falls W times"
LOW = 0.1


class OracleR:
    """`model` with R read from the goal of the episode `env` is running (see the module docstring)."""

    def __init__(self, model: ActionModel, env: Mp3dGraphEnvironment, flip: float = 0.0, seed: int = 0) -> None:
        if not 0.0 <= flip <= 1.0:
            raise ValueError(f"the oracle's flip probability must be in [0, 1], got {flip}")
        self.model = model
        self.env = env
        self.flip = flip
        self.seed = seed
        self.name = f"{model.name}+oracle-r" + (f"(flip {flip:g})" if flip else "")

    def __getattr__(self, attr: str) -> Any:
        # The wrapped model's other parts (warm, done_needs_target, ...) are its own.
        return getattr(self.model, attr)

    def act(self, observation: NavObservation, subtask: str, instruction: str,
            history: Sequence[StepRecord], avoid: frozenset[int] = frozenset()) -> ActionChoice:
        choice = self.model.act(observation, subtask, instruction, history, avoid)
        if choice.move is None:
            return choice
        state = self.env.state
        here, there, goal = state.trajectory[-1], state.neighbours[choice.move], state.episode.path[-1]
        closer = state.graph.closer(there, here, goal)
        if self.flip and random.Random(f"{self.seed}:{state.episode.instr_id}:{len(state.trajectory)}:{there}"
                                       ).random() < self.flip:
            closer = not closer
        return replace(choice, r=HIGH if closer else LOW)
