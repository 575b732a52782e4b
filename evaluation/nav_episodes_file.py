"""`eventkg eval nav --episodes FILE`: every episode as the agent lived it, one JSON object each, in a
JSON list (`NavEpisodeRecord`; the JSON Schema is docs/nav-episodes.schema.json, written by
`python -m evaluation.nav_episodes_file`). The web app draws them (docs/web.md).

A record is built from what the episode engine returns (`NavEpisode`, `EpisodeResult`) and nothing else:
- the agent's path is the loop's trajectory: every move, its own and the walks back, in order. Move m
  (from 1) goes from `agent_path[m - 1]` to `agent_path[m]`;
- the pieces are the loop's attempts in order (a re-planned subtask is a piece of its own); a piece's
  own moves come first, then its walk back (after a backtrack), then the next piece's; the moves of a
  rewind at the end close the path. A count that does not add up to the trajectory is an error, not
  a guess;
- R per own move is the attempt's readings. S per own move is not stored by the loop; it is implied
  by the backtracking rule, where S = 1 ends the subtask at once (priority 1): every move says S = 0
  except, in a piece ended `done`, the decision that ended it, which is its last move when it made
  as many decisions as moves, else a decision without a move at the piece's last viewpoint
  (`done_in_place`). A STOP ends the episode before S is read.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from enum import StrEnum
from pathlib import Path
from typing import Any

from pydantic import BaseModel, Field, TypeAdapter

from kg_schema.errors import BadInput
from services.agent.environments.mp3d_graph import NavEpisode
from services.agent.episode import EpisodeResult, SubtaskAttempt

SCHEMA_FILE = "docs/nav-episodes.schema.json"


class MoveKind(StrEnum):
    OWN = "own"              # a move the action model chose
    WALK_BACK = "walk_back"  # back along the agent's own path after a backtrack
    REWIND = "rewind"        # the rewind at the end (`--rewind best-stop`)


class EpisodeMove(BaseModel):
    move: int = Field(ge=1, description="1-based: the move from agent_path[move - 1] to agent_path[move]")
    viewpoint: str = Field(description="where the move arrived (agent_path[move])")
    kind: MoveKind = Field(description="own (the model's), walk_back (after a backtrack) or rewind")
    piece: int | None = Field(description="index of the piece the move belongs to (null: the rewind)")
    s: int | None = Field(None, ge=0, le=1, description="S reported with an own move (null for the others)")
    r: float | None = Field(None, ge=0, le=1, description="R reported with an own move (null for the others)")


class Piece(BaseModel):
    index: int = Field(ge=0, description="position among the episode's pieces, from 0")
    subtask: str = Field(description="the subtask text the piece executed (base mode: the whole instruction)")
    outcome: str = Field(description="done (S = 1), backtracked (R failing), stopped (the model's STOP), "
                         "exhausted (the step cap), cut (the episode's move budget spent)")
    replan: bool = Field(description="planned by a re-plan after a backtrack")
    reason: str | None = Field(None, description="a backtrack's reason: r_below_threshold or r_falling")
    moves: int = Field(ge=0, description="own moves made in it")
    decisions: int = Field(ge=0, description="the action model's decisions in it (moves, and a STOP or S = 1 in place)")
    first_move: int | None = Field(description="its first own move (null: it made none)")
    last_move: int | None = Field(description="its last own move (null: it made none)")
    walked_back: int = Field(ge=0, description="moves walked back after it (a backtrack)")
    done_in_place: bool = Field(False, description="S = 1 came with a decision that did not move")


class Backtrack(BaseModel):
    piece: int = Field(ge=0, description="the piece R judged failing")
    at_move: int | None = Field(description="the own move after which R fired")
    reason: str | None = Field(description="r_below_threshold or r_falling")
    walk_back: tuple[int, int] | None = Field(description="first and last move of the walk back (null: none)")
    returned_to: str = Field(description="the viewpoint the retry starts from")


class EpisodeMetrics(BaseModel):
    tl: float = Field(description="trajectory length, metres (walks back included)")
    ne: float = Field(description="navigation error: shortest-path distance from the end to the goal, metres")
    sr: float = Field(description="success (R2R: NE < 3 m; REVERIE: the target in view at the end), 0 or 1")
    spl: float = Field(description="success weighted by path length")
    osr: float = Field(description="oracle success: at some viewpoint of the path")


class NavEpisodeRecord(BaseModel):
    instr_id: str = Field(description="the instruction's id (R2R `<path_id>_<i>`, REVERIE `<id>_<i>`)")
    dataset: str = Field(description="r2r or reverie")
    scan: str = Field(description="the Matterport3D scan")
    instruction: str = Field(description="the instruction as given to the agent")
    obj_id: str | None = Field(None, description="REVERIE: the target object")
    gold_path: list[str] = Field(min_length=1, description="the benchmark's path: start first, goal last")
    agent_path: list[str] = Field(min_length=1, description="every viewpoint the agent stood at, in order")
    metrics: EpisodeMetrics
    stopped_by: str = Field(description="stop, planner_done, budget or max_subtasks")
    pieces: list[Piece] = Field(description="the subtasks executed, in order (a re-planned one is a piece too)")
    moves: list[EpisodeMove] = Field(description="one per move of agent_path")
    backtracks: list[Backtrack] = Field(description="every backtrack, in order")
    rewound: int = Field(0, ge=0, description="moves of the rewind at the end")


EPISODES = TypeAdapter(list[NavEpisodeRecord])


def _metrics(values: dict[str, Any]) -> EpisodeMetrics:
    return EpisodeMetrics(tl=values["TL"], ne=values["NE"], sr=values["SR"], spl=values["SPL"], osr=values["OSR"])


def _own_s(attempt: SubtaskAttempt, k: int) -> int:
    """S with the attempt's k-th own move (module docstring: implied by priority 1)."""
    return int(attempt.outcome == "done" and attempt.decisions == attempt.actions and k == attempt.actions - 1)


def episode_record(episode: NavEpisode, result: EpisodeResult) -> NavEpisodeRecord:
    path = list(result.trajectory)
    pieces: list[Piece] = []
    moves: list[EpisodeMove] = []
    backtracks: list[Backtrack] = []

    def add(kind: MoveKind, piece: int | None, s: int | None = None, r: float | None = None) -> int:
        m = len(moves) + 1
        if m >= len(path):
            raise ValueError(f"{episode.instr_id}: the pieces' moves run past the end of the trajectory "
                             f"({len(path) - 1} moves)")
        moves.append(EpisodeMove(move=m, viewpoint=path[m], kind=kind, piece=piece, s=s, r=r))
        return m

    for i, attempt in enumerate(result.attempts):
        own = [add(MoveKind.OWN, i, _own_s(attempt, k), attempt.readings[k] if k < len(attempt.readings) else None)
               for k in range(attempt.actions)]
        back = [add(MoveKind.WALK_BACK, i) for _ in range(attempt.walked_back)]
        pieces.append(Piece(index=i, subtask=attempt.subtask, outcome=attempt.outcome.value, replan=attempt.replan,
                            reason=attempt.reason, moves=attempt.actions, decisions=attempt.decisions,
                            first_move=own[0] if own else None, last_move=own[-1] if own else None,
                            walked_back=attempt.walked_back,
                            done_in_place=attempt.outcome == "done" and attempt.decisions > attempt.actions))
        if attempt.outcome == "backtracked":
            backtracks.append(Backtrack(piece=i, at_move=own[-1] if own else None, reason=attempt.reason,
                                        walk_back=(back[0], back[-1]) if back else None,
                                        returned_to=path[len(moves)]))
    for _ in range(result.rewound):
        add(MoveKind.REWIND, None)
    if len(moves) != len(path) - 1:
        raise ValueError(f"{episode.instr_id}: the pieces account for {len(moves)} moves, the trajectory has "
                         f"{len(path) - 1}")
    return NavEpisodeRecord(instr_id=episode.instr_id, dataset=episode.dataset, scan=episode.scan,
                            instruction=episode.instruction, obj_id=episode.obj_id, gold_path=list(episode.path),
                            agent_path=path, metrics=_metrics(result.metrics), stopped_by=result.stopped_by.value,
                            pieces=pieces, moves=moves, backtracks=backtracks, rewound=result.rewound)


def write_episodes(path: Path, records: Iterable[NavEpisodeRecord]) -> None:
    try:
        Path(path).write_text(EPISODES.dump_json(list(records)).decode())
    except OSError as exc:
        raise BadInput(f"{path}: cannot write it: {exc.strerror or exc}") from None


def json_schema() -> str:
    schema = {"$schema": "https://json-schema.org/draft/2020-12/schema",
              "title": "eventkg eval nav --episodes",
              "description": "A JSON list with one object per episode (evaluation/nav_episodes_file.py).",
              **EPISODES.json_schema()}
    return json.dumps(schema, indent=2, ensure_ascii=False) + "\n"


if __name__ == "__main__":
    print(json_schema(), end="")
