"""The files the page opens, read and checked record by record into what it draws:
- `eval nav --episodes F`: a JSON list of `NavEpisodeRecord` (evaluation.nav_episodes_file), as written;
- `eval nav --trajectories F`: the benchmarks' result format, `[{instr_id, trajectory: [[viewpoint,
  heading, elevation], ...]}]`. It names neither dataset nor split, so the caller says them; the gold
  path, scan and instruction come from that split, and the metrics are scored again by the benchmark's
  rules (services.agent.environments.mp3d_graph.score_trajectory). Repeated viewpoints in a row (a turn
  in place, in other agents' files) are one;
- `eval plan --plans F`: JSON lines, one goal-only ALFRED plan beside its gold one each
  (evaluation.plan_errors.episode_row), with where the plan first leaves the gold one.
A file that cannot be read is a `BadFile` naming the file and the record (its number from 1, and its
id when it has one) and what is wrong there.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any, Literal

from pydantic import BaseModel, Field, ValidationError

from evaluation.nav_episodes_file import EPISODES, EpisodeMetrics, EpisodeMove, MoveKind, NavEpisodeRecord
from evaluation.plan_errors import classify
from kg_schema.errors import BadInput
from kg_schema.records import Subgoal
from services.agent.environments.mp3d_graph import Mp3dWorld, NavEpisode, score_trajectory

FileKind = Literal["episodes", "trajectories", "plans"]


class BadFile(BadInput):
    """A file the page cannot open: `file` and, where one is to blame, `record` (from 1)."""

    def __init__(self, file: str, message: str, record: int | None = None, record_id: str | None = None) -> None:
        where = "" if record is None else f"record {record}" + (f" ({record_id})" if record_id else "") + ": "
        super().__init__(f"{file}: {where}{message}")
        self.file, self.record, self.record_id = file, record, record_id


class PlanRecord(BaseModel):
    """One line of a plans file, with where the plan first leaves the gold one."""

    uid: str = Field(description="the ALFRED task (annotation) id")
    text: str = Field(description="the goal")
    task_type: str | None = None
    scene: str | None = None
    gold: list[list[str] | None] = Field(description="the gold subgoals, each [action, arg, ...]")
    predicted: list[list[str] | None] = Field(description="the planned subgoals, each [action, arg, ...]")
    frame: dict[str, Any] | None = Field(None, description="the goal as the planner read it")
    gold_frame: dict[str, Any] | None = Field(None, description="the goal as ALFRED's pddl_params say")
    exact: bool = Field(False, description="the plan equals the gold one (the HLP criterion)")
    divergence: int | None = Field(None, description="index of the first step where they differ (null: exact)")
    divergence_kind: str | None = Field(None, description="what differs there (evaluation.plan_errors.KINDS)")


class OpenedFile(BaseModel):
    name: str = Field(description="the file's name, as given")
    kind: FileKind = Field(description="what the file holds, read from its records")
    dataset: str | None = Field(None, description="r2r or reverie (episodes and trajectories)")
    split: str | None = Field(None, description="the split a trajectories file was read against")
    episodes: list[NavEpisodeRecord] | None = Field(
        description="the episodes (episodes and trajectories files; else empty); null for an episodes file "
        "opened with records=false (the caller holds them: they are the file's own, checked)")
    plans: list[PlanRecord] = Field(description="the plans (plans files; else empty)")
    scans: list[str] = Field(description="the scans the episodes are in, sorted")


class _Trajectory(BaseModel):
    instr_id: str
    trajectory: list[tuple[str, float, float] | tuple[str] | str] = Field(min_length=1)


def _problem(exc: ValidationError) -> str:
    first = exc.errors()[0]
    where = ".".join(str(p) for p in first.get("loc", ()))
    return f"{where}: {first.get('msg', 'invalid')}" if where else str(first.get("msg", "invalid"))


def _label(item: Any, key: str) -> str | None:
    value = item.get(key) if isinstance(item, dict) else None
    return f"{key} {value}" if isinstance(value, str | int) else None


def _text(name: str, content: str | bytes) -> str:
    if isinstance(content, str):
        return content
    try:
        return content.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise BadFile(name, f"not UTF-8 text (byte {exc.start})") from None


def _records(name: str, content: str) -> tuple[list[Any], bool]:
    """The file's records and whether it is JSON lines (one object per line) rather than one list."""
    try:
        value = json.loads(content)
    except json.JSONDecodeError as whole:
        lines = [(n, line) for n, line in enumerate(content.splitlines(), 1) if line.strip()]
        rows = []
        for n, line in lines:
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as exc:
                if not rows:   # not JSON lines either: say what JSON itself says
                    raise BadFile(name, f"not JSON: {whole.msg} at line {whole.lineno} column {whole.colno}") from None
                raise BadFile(name, f"not JSON: {exc.msg} at column {exc.colno}", record=len(rows) + 1,
                              record_id=f"line {n}") from None
        if not rows:
            raise BadFile(name, "the file is empty") from None
        return rows, True
    if isinstance(value, dict):
        return [value], True
    if not isinstance(value, list):
        raise BadFile(name, "not a JSON list of records (nor JSON lines)")
    if not value:
        raise BadFile(name, "the list holds no records")
    return value, False


def kind_of(name: str, first: Any) -> FileKind:
    if isinstance(first, dict):
        if "agent_path" in first:
            return "episodes"
        if "trajectory" in first:
            return "trajectories"
        if "predicted" in first and "gold" in first:
            return "plans"
    raise BadFile(name, "its first record is none of an episode (eval nav --episodes: agent_path), a trajectory "
                  "(eval nav --trajectories: instr_id, trajectory) or a plan (eval plan --plans: gold, predicted)",
                  record=1)


def _each(name: str, rows: list[Any], key: str, read: Callable[[Any], Any]) -> list[Any]:
    out = []
    for n, row in enumerate(rows, 1):
        try:
            out.append(read(row))
        except ValidationError as exc:
            raise BadFile(name, _problem(exc), record=n, record_id=_label(row, key)) from None
        except BadInput as exc:
            raise BadFile(name, str(exc), record=n, record_id=_label(row, key)) from None
    return out


def _plan(row: Any) -> PlanRecord:
    record = PlanRecord.model_validate(row)

    def subgoals(steps: list[list[str] | None]) -> list[Subgoal | None]:
        return [None if not s else (s[0], tuple(s[1:])) for s in steps]

    found = classify(subgoals(record.predicted), subgoals(record.gold), record.gold_frame)
    if found is None:
        return record.model_copy(update={"exact": True, "divergence": None, "divergence_kind": None})
    return record.model_copy(update={"exact": False, "divergence": found[0], "divergence_kind": found[1]})


class TrajectoryReader:
    """Trajectories of one dataset and split into episode records, with the split's gold paths."""

    def __init__(self, world: Mp3dWorld, by_id: dict[str, NavEpisode], where: str) -> None:
        self.world, self.by_id, self.where = world, by_id, where

    def __call__(self, row: Any) -> NavEpisodeRecord:
        item = _Trajectory.model_validate(row)
        episode = self.by_id.get(item.instr_id)
        if episode is None:
            raise BadInput(f"instr_id {item.instr_id} is not an instruction of {self.where}")
        graph = self.world.graph(episode.scan)
        path: list[str] = []
        for k, step in enumerate(item.trajectory):
            viewpoint = step if isinstance(step, str) else step[0]
            if viewpoint not in graph:
                raise BadInput(f"trajectory.{k}: viewpoint {viewpoint} is not in scan {episode.scan}")
            if path and viewpoint == path[-1]:
                continue
            if path and viewpoint not in graph.graph[path[-1]]:
                raise BadInput(f"trajectory.{k}: {viewpoint} is not a neighbour of {path[-1]} (a trajectory moves "
                               "along the navigation graph's edges)")
            path.append(viewpoint)
        if path[0] != episode.path[0]:
            raise BadInput(f"trajectory.0: {path[0]} is not the instruction's start {episode.path[0]}")
        scores = score_trajectory(self.world, episode, graph, path)
        moves = [EpisodeMove(move=m, viewpoint=vp, kind=MoveKind.OWN, piece=None) for m, vp in enumerate(path[1:], 1)]
        return NavEpisodeRecord(
            instr_id=episode.instr_id, dataset=episode.dataset, scan=episode.scan, instruction=episode.instruction,
            obj_id=episode.obj_id, gold_path=list(episode.path), agent_path=path,
            metrics=EpisodeMetrics(tl=scores["TL"], ne=scores["NE"], sr=scores["SR"], spl=scores["SPL"],
                                   osr=scores["OSR"]),
            stopped_by="unknown", pieces=[], moves=moves, backtracks=[])


SplitLookup = Callable[[str, str], dict[str, NavEpisode]]


def _episodes_file(name: str, episodes: list[NavEpisodeRecord]) -> OpenedFile:
    datasets = sorted({e.dataset for e in episodes})
    return OpenedFile(name=name, kind="episodes", dataset=datasets[0] if len(datasets) == 1 else None,
                      episodes=episodes, plans=[], scans=sorted({e.scan for e in episodes}))


def open_file(name: str, content: str | bytes, world: Mp3dWorld, split_episodes: SplitLookup,
              dataset: str | None = None, split: str | None = None) -> OpenedFile:
    """Read one file (the module docstring); `split_episodes(dataset, split)` gives a split's
    instructions by instr_id, for a trajectories file."""
    text = _text(name, content)
    try:
        # The common case first, all at once: a whole episodes file, valid. Anything else is read
        # record by record below, to name what is wrong where.
        valid = EPISODES.validate_json(text)
    except ValidationError:
        pass
    else:
        if valid:
            return _episodes_file(name, valid)
    rows, _ = _records(name, text)
    kind = kind_of(name, rows[0])
    if kind == "plans":
        return OpenedFile(name=name, kind=kind, episodes=[], plans=_each(name, rows, "uid", _plan), scans=[])
    if kind == "episodes":
        return _episodes_file(name, _each(name, rows, "instr_id", NavEpisodeRecord.model_validate))
    if not dataset or not split:
        raise BadFile(name, "a trajectories file does not say its dataset and split: give both")
    try:
        by_id = split_episodes(dataset, split)
    except BadInput as exc:
        raise BadFile(name, f"cannot read its split: {exc}") from None
    episodes = _each(name, rows, "instr_id", TrajectoryReader(world, by_id, f"{dataset} {split}"))
    return OpenedFile(name=name, kind=kind, dataset=dataset, split=split, episodes=episodes, plans=[],
                      scans=sorted({e.scan for e in episodes}))
