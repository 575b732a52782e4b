"""The EventNav loop on the Matterport3D graph: plan a subtask, let the action model move step by
step reporting (S, R), let the backtracking controller decide, and plan the next subtask or re-plan.

Per subtask (planned by the planner, or the whole instruction in base mode):
- each step the action model chooses a move (executed at once) or STOP, with S and R; (S, R) go to
  the `BacktrackingController` (services/agent/backtracking.py);
- STOP: the episode ends where the agent stands;
- DONE (S = 1): the subtask joins the history H and the planner is asked for the next one;
- BACKTRACK (R < x or R fell W times in a row): the agent walks back along its own trajectory
  (those moves count in TL and, unless the environment says otherwise, in the move budget) and
  asks the planner to re-plan; where it returns to is the `Retry` rule:
  - `start` (the default, the paper's rule): the viewpoint where the subtask started; the retry
    begins afresh there and avoids the failed attempts' first moves;
  - `best-r`: the viewpoint of the subtask's live path (its start, or where a move left it) where R
    was highest (R_START, 0.5, at the start): the paper's "return to where R was high", not only to
    the start. The moves that led there stay the retry's history (the model resumes, it does not
    restart), and the move the abandoned attempt made from there is avoided;
  - `start-unvisited`: as `start`, and the retry never steps onto a viewpoint already visited (the
    candidates' `visited` flag: the abandoned attempts' path is excluded as a whole, not only its
    first move), unless every candidate is visited;
  - `least-sure`: where the attempt most likely went wrong by the model's own confidence, not R:
    the viewpoint of the live path whose decision had the smallest margin (`ActionChoice.margin`,
    top-1 minus top-2 probability; the earliest on a tie), with best-r's mechanics (resume, avoid
    the move made there). With `least_sure_below` m it goes there only when that margin is below m,
    else to the start; a model that reports no margins always returns to the start;
  with `restore_heading` the agent also turns (in place, no move) to face the way it faced when it
  first stood there: after a walk back it faces where it came from, which turns every relative
  direction of the instruction around;
- `max_backtracks` K (optional, not the paper's; None by default): after K backtracks in an episode
  the controller's priority 2 is off for the rest of it (S still ends subtasks);
- EXHAUSTED: `max_steps_per_subtask` steps (by default the move budget) without a decision;
  treated as done (the agent cannot tell it failed), as in the no-backtracking ablation;
- the move budget spent (a BACKTRACK on its last move included: nothing is left to retry with)
  ends the episode.
The episode ends at STOP, when the planner says done, when the move budget is spent, or after
`max_subtasks` executed subtasks (re-plans included).

`rewind` (not the paper's; off by default): when the episode's last subtask ended without the
model judging it done (EXHAUSTED, or the move budget spent), `best-stop` walks the agent back along
that subtask's live path to the viewpoint where the model's STOP probability ("done where I stand",
its S for the place itself) was highest (where it stands is asked too) and ends there: a tactical
rewind in the manner of FAST (Ke et al., CVPR 2019). On REVERIE, whose target gate rules STOP out
wherever the objects around do not name the target, only such viewpoints count. The walk counts in
TL; it needs the walk back off the budget (the environment's `walk_back_in_budget` False), else
the spent budget keeps the agent where it is.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from enum import StrEnum
from typing import Any

from services.agent.action_model import ActionModel, StepRecord
from services.agent.backtracking import R_START, BacktrackingController, Verdict
from services.agent.environments.mp3d_graph import Mp3dGraphEnvironment, NavEpisode, NavObservation
from services.agent.plan import Planner, PlanStep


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


class NavStop(StrEnum):
    STOP = "stop"                    # the action model stopped
    PLANNER_DONE = "planner_done"
    MOVE_BUDGET = "move_budget"
    MAX_SUBTASKS = "max_subtasks"


@dataclass(frozen=True)
class NavAttempt:
    subtask: str
    outcome: str                     # done | backtracked | stopped | exhausted | budget
    moves: int                       # moves made in it (walking back not included)
    steps: int
    reason: str | None = None
    replan: bool = False
    walked_back: int = 0             # moves spent returning to its start after a backtrack
    readings: tuple[float, ...] = () # R after each of its moves (for the evaluation's audit)


@dataclass
class NavResult:
    instr_id: str
    environment: str
    attempts: list[NavAttempt] = field(default_factory=list)
    backtracks: int = 0
    replans: int = 0
    stopped_by: NavStop = NavStop.PLANNER_DONE
    metrics: dict[str, Any] = field(default_factory=dict)
    trajectory: list[str] = field(default_factory=list)
    rewound: int = 0                 # moves of the rewind at the end (0: none)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def run_nav_episode(episode: NavEpisode, env: Mp3dGraphEnvironment, model: ActionModel, planner: Planner,
                    controller: BacktrackingController, *, max_subtasks: int = 30,
                    max_steps_per_subtask: int | None = None, retry: Retry = Retry.START,
                    restore_heading: bool = False, least_sure_below: float | None = None,
                    max_backtracks: int | None = None, rewind: Rewind = Rewind.OFF) -> NavResult:
    """Run one instruction to the end; see the module docstring for the rules. A subtask makes at most
    `max_steps_per_subtask` decisions (None: the episode's move budget, so `--max-moves` is the limit)."""
    if max_backtracks is not None and max_backtracks < 0:
        raise ValueError(f"max_backtracks must be >= 0, got {max_backtracks}")
    step_cap = env.max_moves if max_steps_per_subtask is None else max_steps_per_subtask
    live = controller  # once the episode's backtracks reach max_backtracks: one that judges S only
    obs = env.reset(episode)
    result = NavResult(instr_id=episode.instr_id, environment=env.name)
    task = episode.instruction
    history: list[PlanStep] = []
    step = planner.next(task, None, (), None)
    is_replan = False
    tried: dict[str, frozenset[int]] = {}     # viewpoint -> moves abandoned attempts made from it (this subtask)
    resume: list[StepRecord] = []              # the live path's steps a best-r retry resumes after
    marks = [_Mark(env.state.trajectory[-1], R_START, env.heading)]
    # The last attempt's live path as it left it (marks, steps, subtask): what a rewind walks back along.
    ended: tuple[list[_Mark], list[StepRecord], str] = (marks, [], task)

    while True:
        if step.done:
            result.stopped_by = NavStop.PLANNER_DONE
            break
        if env.moves_left == 0:
            result.stopped_by = NavStop.MOVE_BUDGET
            break
        if len(result.attempts) >= max_subtasks:
            result.stopped_by = NavStop.MAX_SUBTASKS
            break
        if max_backtracks is not None and result.backtracks >= max_backtracks and live is controller:
            live = controller.judging_s_only()
        live.reset()
        moves_before = env.moves
        # The abandoned moves are avoided at the retry's first decision, where it resumes.
        avoid_first = tried.get(marks[-1].viewpoint, frozenset())
        outcome, reason, steps, obs = _attempt(env, model, live, step.text, task, obs, marks, resume,
                                               avoid_first, retry is Retry.UNVISITED and is_replan, step_cap)
        moved = env.moves - moves_before
        walked = 0
        new_steps = steps[len(resume):]
        if outcome == "backtracked":
            walked, marks, resume = _walk_back(env, retry, marks, steps, tried, least_sure_below, restore_heading)
            obs = env.observation()
        readings = tuple(s.choice.r for s in new_steps if s.choice.move is not None)
        result.attempts.append(NavAttempt(step.text, outcome, moved, len(new_steps), reason, is_replan, walked,
                                          readings))
        ended = (marks, resume if outcome == "backtracked" else steps, step.text)

        if outcome == "stopped":
            result.stopped_by = NavStop.STOP
            break
        if outcome == "budget":
            result.stopped_by = NavStop.MOVE_BUDGET
            break
        last = history[-1] if history else None
        if outcome == "backtracked":
            result.backtracks += 1
            result.replans += 1
            step = planner.replan(task, None, tuple(history), last, step, reason or "")
            is_replan = True
        else:
            history.append(step)
            tried, resume = {}, []
            marks = [_Mark(env.state.trajectory[-1], R_START, env.heading)]
            step = planner.next(task, None, tuple(history), step)
            is_replan = False

    if rewind is Rewind.BEST_STOP and result.attempts and result.attempts[-1].outcome in ("exhausted", "budget"):
        path, path_steps, text = ended
        here = model.act(obs, text, task, path_steps)      # asked where it stands too (no move made)
        path = [*path[:-1], replace(path[-1], stop_p=here.stop_p)]
        best = _rewind_point(path)
        if best is not None and best < len(path) - 1:
            result.rewound = env.retrace([m.viewpoint for m in path[best:-1][::-1]], past_budget=True)
    env.stop()
    result.metrics = env.measure()
    result.trajectory = env.trajectory
    return result


def _attempt(env: Mp3dGraphEnvironment, model: ActionModel, live: BacktrackingController, subtask: str,
             task: str, obs: NavObservation, marks: list[_Mark], resume: list[StepRecord],
             avoid_first: frozenset[int], unvisited_only: bool, step_cap: int,
             ) -> tuple[str, str | None, list[StepRecord], NavObservation]:
    """One attempt at a subtask, from where it starts (or resumes after `resume`): the model's moves
    until STOP, DONE, BACKTRACK, the step cap or the budget. Appends a mark per move to `marks`;
    returns (outcome, the backtrack's reason, the steps including `resume`, the observation)."""
    steps: list[StepRecord] = list(resume)
    while True:
        # The budget first: a subtask that spends the episode's last move ends by the budget.
        if env.moves_left == 0:
            return "budget", None, steps, obs
        if len(steps) >= step_cap:
            return "exhausted", None, steps, obs
        avoid = avoid_first if len(steps) == len(resume) else frozenset()
        if unvisited_only:
            avoid = _unvisited_only(obs, avoid)
        choice = model.act(obs, subtask, task, steps, avoid)
        marks[-1] = replace(marks[-1], stop_p=choice.stop_p)
        before = obs
        if choice.move is not None:
            obs = env.move(choice.move)
            marks.append(_Mark(env.state.trajectory[-1], choice.r, env.heading))
        steps.append(StepRecord(before, choice))
        if choice.stop:
            return "stopped", None, steps, obs
        decision = live.observe(choice.s, choice.r)
        if decision.verdict is Verdict.DONE:
            return "done", None, steps, obs
        if decision.verdict is Verdict.BACKTRACK:
            if env.moves_left == 0:
                # No move is left to retry with: the budget ends the attempt, not R (no re-plan,
                # and a rewind may still walk back).
                return "budget", None, steps, obs
            return "backtracked", decision.reason.value if decision.reason else None, steps, obs


def _walk_back(env: Mp3dGraphEnvironment, retry: Retry, marks: list[_Mark], steps: list[StepRecord],
               tried: dict[str, frozenset[int]], least_sure_below: float | None, restore_heading: bool,
               ) -> tuple[int, list[_Mark], list[StepRecord]]:
    """After a backtrack: back along the live path to the retry's return point, the move abandoned
    there added to `tried`. Returns (moves walked, the live path's marks and the steps it resumes after)."""
    # marks[k] is where steps[k] was decided (marks[0] the subtask's start; the last mark, where R
    # fired, is never a return point).
    k = _return_point(retry, marks, steps, least_sure_below)
    abandoned = steps[k].choice.move
    if abandoned is not None:
        tried[marks[k].viewpoint] = tried.get(marks[k].viewpoint, frozenset()) | {abandoned}
    # (When the budget ends on the way back, the episode ends there: the next round stops.)
    walked = env.retrace([m.viewpoint for m in marks[k:-1][::-1]])
    marks = marks[:k + 1]
    if restore_heading:
        env.turn(marks[-1].heading - env.heading)
    return walked, marks, steps[:k]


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
