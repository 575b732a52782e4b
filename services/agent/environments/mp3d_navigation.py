"""Navigation on the Matterport3D graph as an `Environment` of the episode engine: the action model
moves step by step on `Mp3dGraphEnvironment` reporting (S, R), and a backtrack walks the agent back
along its own trajectory by a retry rule.

Per subtask (planned by the planner, or the whole instruction in base mode), each step the action
model chooses a move (executed at once), STOP (the episode ends where the agent stands) or "done
here" (S = 1 without a move). A subtask makes at most `step_cap` decisions (None: the move budget).

After a BACKTRACK the agent walks back (those moves count in TL and, unless the graph environment
says otherwise, in the move budget); where it returns to is the `Retry` rule:
- `start` (the default, the paper's rule): the viewpoint where the subtask started; the retry begins
  afresh there and avoids the failed attempts' first moves;
- `best-r`: the viewpoint of the subtask's live path (its start, or where a move left it) where R was
  highest (R_START, 0.5, at the start): the paper's "return to where R was high". The moves that led
  there stay the retry's history (the model resumes, it does not restart), and the move the
  abandoned attempt made from there is avoided;
- `start-unvisited`: as `start`, and the retry never steps onto a viewpoint already visited (the
  candidates' `visited` flag), unless every candidate is visited;
- `least-sure`: where the attempt most likely went wrong by the model's own confidence: the viewpoint
  of the live path whose decision had the smallest margin (top-1 minus top-2 probability; the
  earliest on a tie), with best-r's mechanics. With `least_sure_below` m it goes there only when that
  margin is below m, else to the start; a model that reports no margins always returns to the start.
With `restore_heading` the agent also turns in place to face the way it faced when it first stood
there (after a walk back it faces where it came from, which turns every relative direction around).

`rewind` (not the paper's; off by default): when the episode's last subtask ended without the model
judging it done (EXHAUSTED, or the budget spent), `best-stop` walks the agent back along that
subtask's live path to the viewpoint where the model's STOP probability was highest (where it stands
is asked too) and ends there, in the manner of FAST (Ke et al., CVPR 2019). On REVERIE, whose target
gate rules STOP out wherever the objects around do not name the target, only such viewpoints count.
The walk counts in TL; it needs the walk back off the budget, else the spent budget keeps the agent
where it is.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace
from enum import StrEnum
from typing import Any

from services.agent.action_model import ActionModel, StepRecord
from services.agent.backtracking import R_START
from services.agent.environments.base import ActionSignal, Environment, Finish, Observation, Settled, SubtaskOutcome
from services.agent.environments.mp3d_graph import Mp3dGraphEnvironment, NavEpisode, NavObservation
from services.agent.plan import PlanStep

NAV_MAX_SUBTASKS = 30  # executed subtasks (re-plans included) before an episode is ended


class Retry(StrEnum):
    START = "start"      # back to the subtask's start; avoid the failed first moves there
    BEST_R = "best-r"    # back to where R was highest on the live path; resume from there
    UNVISITED = "start-unvisited"   # back to the start; the retry never steps onto a viewpoint already visited
    LEAST_SURE = "least-sure"        # back to the live path's least sure decision (smallest margin); resume there


class Rewind(StrEnum):
    OFF = "off"
    BEST_STOP = "best-stop"   # at an unfinished last subtask: back to where the model's STOP probability was highest


@dataclass(frozen=True)
class _Mark:
    """A viewpoint of the subtask's live path: where, R on arriving, the heading the agent had, and
    STOP's probability at the latest decision made there (None: not decided yet, or STOP ruled out)."""

    viewpoint: str
    r: float
    heading: float
    stop_p: float | None = None


class Mp3dNavigation(Environment[NavEpisode]):
    """The action model on the navigation graph, with the retry rule of a backtrack and the rewind."""

    def __init__(self, graph_env: Mp3dGraphEnvironment, model: ActionModel, *, retry: Retry = Retry.START,
                 restore_heading: bool = False, least_sure_below: float | None = None,
                 rewind: Rewind = Rewind.OFF, step_cap: int | None = None) -> None:
        self.graph_env = graph_env
        self.model = model
        self.retry = retry
        self.restore_heading = restore_heading
        self.least_sure_below = least_sure_below
        self.rewind = rewind
        self.step_cap = step_cap
        self.name = graph_env.name

    # --- the engine's contract ---

    def reset(self, episode: NavEpisode) -> Observation:
        self.obs: NavObservation = self.graph_env.reset(episode)
        self.task = episode.instruction
        self.instr_id = episode.instr_id
        self.tried: dict[str, frozenset[int]] = {}   # viewpoint -> moves abandoned attempts made from it
        self.resume: list[StepRecord] = []            # the live path's steps a best-r retry resumes after
        self.marks = [self._mark_here()]
        self.steps: list[StepRecord] = []
        self.subtask = self.task
        self.is_replan = False
        # The last attempt's live path as it left it (marks, steps, subtask): what a rewind walks back along.
        self.ended: tuple[list[_Mark], list[StepRecord], str] = (self.marks, [], self.task)
        return self.observation()

    def observation(self) -> Observation:
        return Observation(task=self.task, caption=None, episode_id=self.instr_id)

    @property
    def actions_used(self) -> int:
        return self.graph_env.moves

    @property
    def actions_left(self) -> int:
        return self.graph_env.moves_left

    def execute(self, subtask: PlanStep) -> Iterator[ActionSignal]:
        """One attempt at `subtask` from where it starts (or resumes after `resume`): a signal per decision."""
        env = self.graph_env
        self.subtask = subtask.text
        step_cap = env.max_moves if self.step_cap is None else self.step_cap
        # The abandoned moves are avoided at the retry's first decision, where it resumes.
        avoid_first = self.tried.get(self.marks[-1].viewpoint, frozenset())
        unvisited_only = self.retry is Retry.UNVISITED and self.is_replan
        self.steps = list(self.resume)
        while len(self.steps) < step_cap:
            avoid = avoid_first if len(self.steps) == len(self.resume) else frozenset()
            if unvisited_only:
                avoid = _unvisited_only(self.obs, avoid)
            choice = self.model.act(self.obs, subtask.text, self.task, self.steps, avoid)
            self.marks[-1] = replace(self.marks[-1], stop_p=choice.stop_p)
            before = self.obs
            if choice.move is not None:
                self.obs = env.move(choice.move)
                self.marks.append(_Mark(env.state.trajectory[-1], choice.r, env.heading))
            self.steps.append(StepRecord(before, choice))
            yield ActionSignal(choice.s, choice.r, stop=choice.stop, moved=choice.move is not None)

    def settle(self, outcome: SubtaskOutcome) -> Settled:
        if outcome is SubtaskOutcome.BACKTRACKED:
            walked = self._walk_back()
            self.obs = self.graph_env.observation()
            self.ended = (self.marks, self.resume, self.subtask)
            self.is_replan = True
            return Settled(walked)
        self.ended = (self.marks, self.steps, self.subtask)
        if outcome in (SubtaskOutcome.DONE, SubtaskOutcome.EXHAUSTED):
            self.tried, self.resume = {}, []
            self.marks = [self._mark_here()]
            self.is_replan = False
        return Settled()

    def finish(self, last: SubtaskOutcome | None) -> Finish:
        rewound = 0
        if self.rewind is Rewind.BEST_STOP and last in (SubtaskOutcome.EXHAUSTED, SubtaskOutcome.CUT):
            path, path_steps, text = self.ended
            here = self.model.act(self.obs, text, self.task, path_steps)   # asked where it stands too
            path = [*path[:-1], replace(path[-1], stop_p=here.stop_p)]
            best = _rewind_point(path)
            if best is not None and best < len(path) - 1:
                rewound = self.graph_env.retrace([m.viewpoint for m in path[best:-1][::-1]], past_budget=True)
        self.graph_env.stop()
        return Finish(rewound, tuple(self.graph_env.trajectory))

    def measure(self) -> dict[str, Any]:
        return self.graph_env.measure()

    # --- the retry rule ---

    def _mark_here(self) -> _Mark:
        return _Mark(self.graph_env.state.trajectory[-1], R_START, self.graph_env.heading)

    def _walk_back(self) -> int:
        """Back along the live path to the retry's return point, the move abandoned there added to
        `tried`; the live path's marks and the steps it resumes after are cut there. Returns the moves walked."""
        marks, steps = self.marks, self.steps
        # marks[k] is where steps[k] was decided (marks[0] the subtask's start; the last mark, where R
        # fired, is never a return point).
        k = _return_point(self.retry, marks, steps, self.least_sure_below)
        abandoned = steps[k].choice.move
        if abandoned is not None:
            self.tried[marks[k].viewpoint] = self.tried.get(marks[k].viewpoint, frozenset()) | {abandoned}
        # (When the budget ends on the way back, the episode ends there: the next round stops.)
        walked = self.graph_env.retrace([m.viewpoint for m in marks[k:-1][::-1]])
        self.marks = marks[:k + 1]
        if self.restore_heading:
            self.graph_env.turn(self.marks[-1].heading - self.graph_env.heading)
        self.resume = steps[:k]
        return walked


def _return_point(retry: Retry, marks: list[_Mark], steps: list[StepRecord], least_sure_below: float | None) -> int:
    """The index k of the live path's mark a backtrack returns to (steps[k] was decided there)."""
    decided = range(len(marks) - 1)
    if retry is Retry.BEST_R:
        return max(decided, key=lambda j: (marks[j].r, -j))
    if retry is Retry.LEAST_SURE:
        margins = [m for j in decided if (m := steps[j].choice.margin) is not None]
        if not margins or len(margins) < len(decided):
            return 0      # a model without margins: the start rule
        k = min(decided, key=lambda j: (margins[j], j))
        return k if least_sure_below is None or margins[k] < least_sure_below else 0
    return 0


def _rewind_point(marks: list[_Mark]) -> int | None:
    """The live path's mark with the highest STOP probability (the later one on a tie), None if none has one."""
    scored = [(m.stop_p, j) for j, m in enumerate(marks) if m.stop_p is not None]
    return max(scored)[1] if scored else None


def _unvisited_only(obs: NavObservation, avoid: frozenset[int]) -> frozenset[int]:
    """`avoid` plus every candidate leading to a viewpoint already visited (the abandoned attempts'),
    unless that would leave no candidate at all."""
    visited = frozenset(c.index for c in obs.candidates if c.visited)
    wider = avoid | visited
    return wider if len(wider) < len(obs.candidates) else avoid
