"""The small action model's contract (paper section 5.2): per step, the next move plus S and R.

Given the observation, the current subtask (a sub-instruction planned by the planner, or the whole
instruction in base mode), the whole instruction and the steps taken so far in this subtask, the
model answers one `ActionChoice`:
- `move`: the index of a navigable candidate of the observation, or None;
- `stop`: True when it judges the navigation over (the agent stops where it is);
- `s`: 1 when it judges the subtask done (output 1 of the paper's model);
- `r`: in [0, 1], its probability that the subtask is going to be completed (output 2);
- `margin`: optional, how sure the choice was: the top-1 minus the top-2 probability over the
  options it could take (the allowed candidates + STOP); a learned model reports it, a heuristic or
  scripted one may leave it None (the `least-sure` retry then returns to the subtask's start);
- `stop_p`: optional, the probability the model gave STOP here ("done where I stand"), None where
  STOP was ruled out (REVERIE's target gate) or the model has none; the `best-stop` rewind reads it.
A choice with neither a move nor a stop must say S = 1 (the subtask is already done where it stands).

`avoid` holds the candidate indices of moves that abandoned attempts of this subtask already made
from where the agent stands (it walked back there after a backtrack; the loop passes them at the
retry's first decision only, empty otherwise); a model should not choose them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from services.agent.environments.mp3d_graph import NavObservation


@dataclass(frozen=True)
class ActionChoice:
    move: int | None
    s: int
    r: float
    stop: bool = False
    margin: float | None = None
    stop_p: float | None = None

    def __post_init__(self) -> None:
        if self.s not in (0, 1):
            raise ValueError(f"S must be 0 or 1, got {self.s!r}")
        if not 0.0 <= self.r <= 1.0:
            raise ValueError(f"R must be in [0, 1], got {self.r!r}")
        if self.margin is not None and not 0.0 <= self.margin <= 1.0:
            raise ValueError(f"the margin must be in [0, 1], got {self.margin!r}")
        if self.stop_p is not None and not 0.0 <= self.stop_p <= 1.0:
            raise ValueError(f"the STOP probability must be in [0, 1], got {self.stop_p!r}")
        if self.move is None and not self.stop and self.s != 1:
            raise ValueError("a choice without a move or a stop must say S = 1")
        if self.move is not None and self.stop:
            raise ValueError("a choice cannot both move and stop")


@dataclass(frozen=True)
class StepRecord:
    """One step the agent took within the current subtask: what it saw and what it chose."""

    observation: NavObservation
    choice: ActionChoice


class ActionModel(Protocol):
    name: str

    def act(self, observation: NavObservation, subtask: str, instruction: str,
            history: Sequence[StepRecord], avoid: frozenset[int] = frozenset()) -> ActionChoice:
        """The next move (or stop) and (S, R) for the current subtask."""
        ...


class ScriptedActionModel:
    """Replays a fixed list of choices, in order (for tests); when the script ends it stops."""

    name = "scripted"

    def __init__(self, script: Sequence[ActionChoice]) -> None:
        self.script = list(script)
        self.calls: list[tuple[str, int, frozenset[int]]] = []  # (subtask, history length, avoid) per call
        self._next = 0

    def act(self, observation: NavObservation, subtask: str, instruction: str,
            history: Sequence[StepRecord], avoid: frozenset[int] = frozenset()) -> ActionChoice:
        self.calls.append((subtask, len(history), avoid))
        if self._next >= len(self.script):
            return ActionChoice(None, 1, 1.0, stop=True)
        choice = self.script[self._next]
        self._next += 1
        return choice
