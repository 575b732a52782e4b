"""Offline plan evaluation on ALFRED (docs/evaluation.md): plans from the goal alone, scored
against the expert subgoals, plus episodes in the ALFRED subgoal replay environment.

Metrics (NoOp is never part of a plan):
- `hlp_accuracy`: the predicted (action, args) sequence, planned step by step from the goal alone
  (each step sees its own earlier predictions as history), equals the expert's raw `plan.high_pddl`
  exactly (NoOp excluded), navigation targets included (LLM-Planner's high-level-planning accuracy);
  `hlp_accuracy_aligned` scores the same plans against the reader's aligned subtask list instead,
  which merges two identical consecutive subgoals for the annotations that describe them in one
  sentence (`hlp_gold_differs` counts those episodes);
- `interaction_accuracy` (and `_aligned`): the same with GotoLocation removed from both sequences;
- `next_subtask_accuracy`: given the expert history (the aligned list), the next predicted
  (action, args) is right (averaged over steps);
- `replay`: SR, strict SR, GC, PLWSR, PLWGC of episodes in the ALFRED subgoal replay environment
  (services.agent; expert subgoals, not the AI2-THOR simulator), with the backtracking controller
  on or off, and `signal`: `oracle` (S and R are the noise-free training labels of the subgoal being
  executed) or the `SignalNoise` used.
The planner runs in-process; its knowledge comes from a live kg_api over HTTP (a graph built from
the train split): L, the similar tasks' chains, and the kg policy's plan model (the graph's train
chains, `GET /v1/tasks`). The data folder gives only the evaluated split (and the oracles' labels).
Before anything runs, `check_splits` refuses a plan-model split that overlaps the evaluated one and
`check_provenance` refuses a graph whose Load provenance holds the evaluated split's tasks.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from pydantic import ConfigDict, Field, field_validator

from evaluation.leak_guard import SplitLeak, refuse_environments, refuse_loads
from evaluation.plan_baselines import (
    NEAREST_GOAL,
    ORACLE_MODE_PLAN,
    NearestGoalCopy,
    NoNamedSourceKg,
    OracleFrameKg,
    OracleModePlan,
    gold_frame,
)
from evaluation.plan_errors import episode_row
from kg_schema.graph import Dataset, task_uid
from kg_schema.modes import values
from kg_schema.records import Subgoal, Subtask, TaskRecord, normalise_subgoal
from kg_schema.splits import CARVED_SPLITS, splits_overlap
from services.agent.backtracking import BacktrackingController
from services.agent.environments.alfred_replay import (
    STRICT_DEFINITION,
    AlfredReplayEnvironment,
    SignalNoise,
    gold_subgoals,
)
from services.agent.episode import run_episode
from services.agent.metrics import alfred_summary
from services.agent.plan import PlanStep
from services.agent.settings import AgentSettings
from services.ingest.readers import read_dataset
from services.ingest.readers.alfred import subgoals
from services.kg_api.client import AsyncKgApiClient, KgApiNotFound, RetryPolicy
from services.planner.alfred.plan_model import AlfredPlanModel
from services.planner.alfred.source import load_plan_model
from services.planner.core import PlannerCore, from_wire, query_of, to_wire
from services.planner.knowledge import Knowledge
from services.planner.policies.base import Policy
from services.planner.policies.kg_config import KgPolicyConfig
from services.planner.policies.llm_client import ChatClient
from services.planner.schemas import PlanMode, PlanRequest, PlanResponse, ReplanRequest
from services.planner.settings import PlannerSettings, PolicyName
from services.planner.wiring import build_core as build_core_of
from services.planner.wiring import build_policies

EXTRA_STEPS = 10               # a rollout may run this many steps past the expert's length
EVAL_CACHE_SIZE = 200_000      # retrieval answers kept during one evaluation (see Knowledge)
PROVENANCE_PROBES = 20         # evaluated tasks looked up by uid in the graph (besides the Load check)
HLP_GOLD = "plan.high_pddl without NoOp (raw)"
SR_DEFINITION = ("all gold subgoals done in order; a wrong subtask that is not backtracked joins the "
                 "history and the gold pointer stays, so without backtracking this is 'the gold sequence "
                 "is an ordered subsequence of the executed plan'")


class EvalOptions(KgPolicyConfig):
    """One `eventkg eval plan` run: the kg policy's configuration (KgPolicyConfig), what it runs on,
    and the ablations (oracle grounding, the named source, the replay's signal noise)."""

    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=True)

    alfred_dir: Path
    split: str
    policy: str = Field(default=PolicyName.KG.value,
                        description=f"kg, llm, or a baseline: {NEAREST_GOAL}, {ORACLE_MODE_PLAN}")
    mode: PlanMode = PlanMode.PLAN_S
    backtrack: bool = False
    limit: int | None = Field(default=None, ge=0)
    kg_url: str = "http://127.0.0.1:8100"
    k: int = Field(default=5, ge=1, le=100)
    use_scene: bool = Field(default=False, description="give the planner the scene id (scene-conditioned priors)")
    train_split: str = "train"
    train_limit: int | None = Field(default=None, ge=1)
    oracle_grounding: bool = Field(default=False, description="ORACLE ablation: the gold pddl_params as the frame")
    concurrency: int = Field(default=16, ge=1, le=256)
    progress: bool = True
    named_source: bool = Field(default=True, description="ablation: false, ignore a source the goal names")
    signal_noise: SignalNoise = Field(default_factory=SignalNoise,
                                      description="the replay's S/R noise [s_flip, r_std] (none: the oracle signal)")
    signal_seed: int = 0
    plans: Path | None = Field(default=None, description="write each episode's plan here (JSON lines)")

    @field_validator("policy")
    @classmethod
    def _known_policy(cls, value: str) -> str:
        known = [*values(PolicyName), NEAREST_GOAL, ORACLE_MODE_PLAN]
        if value not in known:
            raise ValueError(f"policy must be one of {', '.join(known)}")
        return value

    @field_validator("signal_noise", mode="before")
    @classmethod
    def _noise(cls, value: Any) -> Any:
        if isinstance(value, list | tuple):
            if len(value) != 2:
                raise ValueError("signal_noise is [s_flip, r_std]")
            return SignalNoise(float(value[0]), float(value[1]))
        return value

    def policy_config(self) -> KgPolicyConfig:
        return KgPolicyConfig(**self.model_dump(include=set(KgPolicyConfig.model_fields)))


@dataclass
class Episode:
    record: TaskRecord
    scene: str | None
    gold: list[Subgoal | None]          # normalise_subgoal keys of the expert subgoals (reader-aligned)
    gold_raw: list[Subgoal | None] = field(default_factory=list)  # the same from the raw high_pddl
    predicted: list[Subgoal | None] = field(default_factory=list)
    next_right: int = 0
    fallbacks: int = 0
    frame: dict[str, Any] | None = None  # the goal as the policy read it (its answers' `grounding`)


def _key(action: str | None, args: Sequence[str] | None) -> Subgoal | None:
    return normalise_subgoal(action, tuple(args) if args is not None else None)


def interactions(plan: Sequence[Subgoal | None]) -> list[Subgoal | None]:
    return [s for s in plan if s is None or s[0].lower() != "gotolocation"]


def hlp_scores(pairs: Sequence[tuple[Sequence[Subgoal | None], Sequence[Subgoal | None]]]) -> dict[str, float]:
    """(predicted, gold) plans -> exact-match accuracy with and without navigation."""
    if not pairs:
        return {"hlp_accuracy": 0.0, "interaction_accuracy": 0.0}
    exact = sum(list(p) == list(g) for p, g in pairs)
    inter = sum(interactions(p) == interactions(g) for p, g in pairs)
    return {"hlp_accuracy": exact / len(pairs), "interaction_accuracy": inter / len(pairs)}


def _scene_of(record: TaskRecord, data_dir: Path, cache: dict[str, str | None]) -> str | None:
    if record.file not in cache:
        path = Path(record.file) if Path(record.file).is_absolute() else data_dir / record.file
        try:
            cache[record.file] = json.loads(path.read_text())["scene"]["floor_plan"]
        except (OSError, ValueError, KeyError, TypeError):
            cache[record.file] = None
    return cache[record.file]


def gold_frames(opts: EvalOptions) -> dict[str, Any]:
    """Oracle ablations only: each evaluated goal's gold pddl_params as a frame, by goal text."""
    records, _ = read_dataset(Dataset.ALFRED, opts.alfred_dir, opts.split, limit=opts.limit)
    return {r.text: gold_frame(_traj(r, opts.alfred_dir)) for r in records}


def load_train_plans(opts: EvalOptions) -> list[tuple[Any, tuple[Subgoal, ...]]]:
    """(gold frame, plan) of every train annotation, for the oracle most-common-plan baseline."""
    records, _ = read_dataset(Dataset.ALFRED, opts.alfred_dir, opts.train_split, limit=opts.train_limit)
    out = []
    for r in records:
        plan = tuple(s.subgoal for s in gold_subgoals(r) if s.subgoal is not None)
        out.append((gold_frame(_traj(r, opts.alfred_dir)), plan))
    return out


@lru_cache(maxsize=8192)
def _read_traj(path: Path) -> dict[str, Any]:
    loaded: dict[str, Any] = json.loads(path.read_text())
    return loaded


def _traj(record: TaskRecord, data_dir: Path) -> dict[str, Any]:
    """The record's traj_data.json (several annotations share one file: read once)."""
    return _read_traj(Path(record.file) if Path(record.file).is_absolute() else data_dir / record.file)


def raw_gold(record: TaskRecord, data_dir: Path) -> list[Subgoal | None]:
    """The expert's `plan.high_pddl` (action, args) without NoOp, as the trajectory file has it."""
    return [_key(g.action, g.args) for g in subgoals(_traj(record, data_dir))]


def write_plans(path: Path, episodes: Sequence[Episode], data_dir: Path) -> None:
    """Each episode's goal-only plan beside the gold one and both readings of the goal, one JSON line each."""
    with path.open("w") as fh:
        for ep in episodes:
            r = ep.record
            row = episode_row(r.source_id, r.text, r.task_type, r.scene, ep.gold_raw, ep.predicted, ep.frame,
                              asdict(gold_frame(_traj(r, data_dir))))
            fh.write(json.dumps(row) + "\n")


def load_episodes(opts: EvalOptions) -> list[Episode]:
    records, _ = read_dataset(Dataset.ALFRED, opts.alfred_dir, opts.split, limit=opts.limit)
    scenes: dict[str, str | None] = {}
    episodes = []
    for r in records:
        gold = [_key(s.action, s.args) for s in gold_subgoals(r)]
        if gold:
            episodes.append(Episode(r, _scene_of(r, opts.alfred_dir, scenes) if opts.use_scene else None, gold,
                                    raw_gold(r, opts.alfred_dir)))
    return episodes


def check_splits(opts: EvalOptions) -> None:
    """Refuse a plan model learnt from the evaluated tasks (`--train-split` overlapping `--split`)."""
    if splits_overlap(opts.train_split, opts.split):
        hint = " (use --train-split train-fit)" if opts.split in CARVED_SPLITS else ""
        raise SplitLeak(f"--train-split {opts.train_split} holds the tasks of the evaluated split "
                        f"{opts.split}{hint}")


async def check_provenance(client: AsyncKgApiClient, opts: EvalOptions, episodes: Sequence[Episode]) -> None:
    """Refuse a graph that holds tasks of the evaluated split: by its Load provenance (`/v1/stats`),
    then by looking a few evaluated tasks up by uid under every split name that would hold them."""
    stats = await client.stats()
    refuse_loads(stats.loads, [Dataset.ALFRED.value], opts.split, opts.kg_url)
    splits = {opts.split, *(ld.split for ld in stats.loads if ld.split)}
    for ep in episodes[:PROVENANCE_PROBES]:
        for split in sorted(s for s in splits if splits_overlap(s, opts.split)):
            uid = task_uid(Dataset.ALFRED, split, ep.record.source_id)
            try:
                await client.task(uid)
            except KgApiNotFound:
                continue
            raise SplitLeak(f"the graph at {opts.kg_url} holds task {uid} of the evaluated split {opts.split} "
                            "(no Load records it)")


class Evaluator:
    def __init__(self, core: PlannerCore, policy: Policy, opts: EvalOptions) -> None:
        self.core = core
        self.policy = policy
        self.opts = opts

    async def plan(self, request: PlanRequest) -> PlanResponse:
        return await self.core.plan(request, self.policy)

    def request(self, ep: Episode, history: Sequence[Subtask], failed: Subtask | None = None,
                reason: str | None = None, earlier: Sequence[Subtask] = ()) -> PlanRequest:
        body: dict[str, Any] = {
            "task": ep.record.text, "history": [to_wire(s) for s in history], "mode": self.opts.mode,
            "dataset": Dataset.ALFRED, "k": self.opts.k, "scene": ep.scene}
        if failed is not None:
            return ReplanRequest(**body, failed_subtask=to_wire(failed), reason=reason or "failed",
                                 earlier_failures=[to_wire(s) for s in earlier])
        return PlanRequest(**body)

    async def rollout(self, ep: Episode) -> None:
        history: list[Subtask] = []
        ep.frame = None
        for _ in range(len(ep.gold) + EXTRA_STEPS):
            answer = await self.plan(self.request(ep, history))
            ep.fallbacks += answer.fallback
            ep.frame = ep.frame or answer.grounding
            if answer.done or answer.subtask is None:
                break
            history.append(from_wire(answer.subtask))
        ep.predicted = [_key(s.action, s.args) for s in history]

    async def next_steps(self, ep: Episode) -> None:
        gold = gold_steps(ep)
        for i, expected in enumerate(ep.gold):
            answer = await self.plan(self.request(ep, gold[:i]))
            got = _key(answer.subtask.action, answer.subtask.args) if answer.subtask else None
            ep.next_right += got == expected


class SyncPlanner:
    """The episode loop's Planner protocol over the async core, for episodes run in worker threads."""

    def __init__(self, evaluator: Evaluator, ep: Episode, loop: asyncio.AbstractEventLoop) -> None:
        self.evaluator, self.ep, self.loop = evaluator, ep, loop
        self._failures: list[Subtask] = []  # failed attempts at the current step, oldest first

    def _ask(self, request: PlanRequest) -> PlanStep:
        answer: PlanResponse = asyncio.run_coroutine_threadsafe(self.evaluator.plan(request),
                                                                self.loop).result()
        if answer.done or answer.subtask is None:
            return PlanStep(text="", done=True)
        s = answer.subtask
        return PlanStep(s.text, s.action, tuple(s.args) if s.args is not None else None)

    def next(self, task: str, caption: str | None, history: Sequence[PlanStep],
             last_subtask: PlanStep | None) -> PlanStep:
        self._failures = []
        return self._ask(self.evaluator.request(self.ep, [_from_plan_step(h) for h in history]))

    def replan(self, task: str, caption: str | None, history: Sequence[PlanStep], last_subtask: PlanStep | None,
               failed_subtask: PlanStep, reason: str) -> PlanStep:
        failed = _from_plan_step(failed_subtask)
        request = self.evaluator.request(self.ep, [_from_plan_step(h) for h in history], failed, reason,
                                         earlier=list(reversed(self._failures)))
        self._failures.append(failed)
        return self._ask(request)


def gold_steps(ep: Episode) -> list[Subtask]:
    return [Subtask(s.text, s.action, s.args) for s in gold_subgoals(ep.record)]


def _from_plan_step(p: PlanStep) -> Subtask:
    return Subtask(p.text or " ".join((p.action or "", *(p.args or ()))) or "subtask", p.action, p.args)


async def _run_all(items: Sequence[Episode], fn: Callable[[Episode], Any], concurrency: int, desc: str,
                   progress: bool) -> list[Any]:
    from tqdm import tqdm

    gate = asyncio.Semaphore(concurrency)
    bar = tqdm(total=len(items), desc=desc, unit="ep", disable=not progress, leave=False)

    async def one(ep: Episode) -> Any:
        async with gate:
            result = await fn(ep)
            bar.update(1)
            return result

    try:
        return await asyncio.gather(*(one(ep) for ep in items))
    finally:
        bar.close()


async def evaluate_async(opts: EvalOptions, core: PlannerCore, policy: Policy,
                         episodes: list[Episode] | None = None) -> dict[str, Any]:
    started = time.perf_counter()
    episodes = load_episodes(opts) if episodes is None else episodes
    if not episodes:
        raise ValueError(f"no ALFRED episodes in {opts.alfred_dir} split {opts.split}")
    ev = Evaluator(core, policy, opts)
    await _run_all(episodes, ev.rollout, opts.concurrency, "goal-only plans", opts.progress)
    await core.knowledge.prefetch([query_of(ev.request(ep, gold_steps(ep)[:i]))
                                   for ep in episodes for i in range(1, len(ep.gold))])
    await _run_all(episodes, ev.next_steps, opts.concurrency, "next subtask", opts.progress)

    loop = asyncio.get_running_loop()
    agent = AgentSettings(backtracking=opts.backtrack)

    def env_factory() -> AlfredReplayEnvironment:
        return AlfredReplayEnvironment(noise=opts.signal_noise, seed=opts.signal_seed)

    def episode(ep: Episode) -> dict[str, Any]:
        controller = BacktrackingController.from_settings(agent, Dataset.ALFRED)
        result = run_episode(SyncPlanner(ev, ep, loop), env_factory(), ep.record, controller,
                             max_subtasks=len(ep.gold) + EXTRA_STEPS + 10, max_actions=agent.max_actions)
        return {**result.metrics, "replans": result.replans}

    async def replay(ep: Episode) -> dict[str, Any]:
        return await asyncio.to_thread(episode, ep)

    measured = await _run_all(episodes, replay, opts.concurrency, "replay episodes", opts.progress)
    return summarise(opts, episodes, measured, time.perf_counter() - started)


def signal_of(opts: EvalOptions) -> tuple[str, dict[str, Any] | None]:
    """The replay's signal label and, when noisy, its parameters."""
    noise = opts.signal_noise
    if noise.oracle:
        return "oracle", None
    return noise.label(opts.signal_seed), {"s_flip": noise.s_flip, "r_std": noise.r_std, "seed": opts.signal_seed}


def summarise(opts: EvalOptions, episodes: Sequence[Episode], measured: Sequence[dict[str, Any]],
              seconds: float) -> dict[str, Any]:
    """The result JSON of one evaluation (keys in docs/evaluation.md)."""
    summary = alfred_summary(measured)
    steps = sum(len(ep.gold) for ep in episodes)
    raw = hlp_scores([(ep.predicted, ep.gold_raw) for ep in episodes])
    aligned = hlp_scores([(ep.predicted, ep.gold) for ep in episodes])
    signal, noise = signal_of(opts)
    return {
        "split": opts.split, "train_split": opts.train_split, "policy": opts.policy, "mode": opts.mode.value,
        "backtrack": opts.backtrack, "oracle_grounding": opts.oracle_grounding, "graph_weight": opts.graph_weight,
        "named_source": opts.named_source, "source_every_fetch": opts.source_every_fetch,
        "chain_weight": opts.chain_weight, "chain_k": opts.chain_k,
        "goal_k": opts.goal_k, "similar_parts": list(opts.similar_parts), "scene_k": opts.scene_k,
        "scene_vote": opts.scene_vote, "scene_share": opts.scene_share, "scene_priors": opts.use_scene, "k": opts.k,
        "episodes": len(episodes),
        **raw, "hlp_gold": HLP_GOLD,
        "hlp_accuracy_aligned": aligned["hlp_accuracy"],
        "interaction_accuracy_aligned": aligned["interaction_accuracy"],
        "hlp_gold_differs": sum(ep.gold != ep.gold_raw for ep in episodes),
        "next_subtask_accuracy": sum(ep.next_right for ep in episodes) / steps, "next_subtask_steps": steps,
        "llm_fallbacks": sum(ep.fallbacks for ep in episodes),
        "replay": {"environment": summary["environment"], "signal": signal, "signal_noise": noise,
                   "sr": summary["SR"],
                   "strict_sr": sum(bool(m["strict_success"]) for m in measured) / len(measured),
                   "gc": summary["GC"], "plwsr": summary["PLWSR"], "plwgc": summary["PLWGC"],
                   "replans": sum(m["replans"] for m in measured),
                   "sr_definition": SR_DEFINITION, "strict_sr_definition": STRICT_DEFINITION},
        "seconds": round(seconds, 1),
    }


def build_core(opts: EvalOptions, settings: PlannerSettings, client: AsyncKgApiClient,
               plan_model: AlfredPlanModel | None, chat: ChatClient | None,
               frames: dict[str, Any] | None = None) -> tuple[PlannerCore, Policy]:
    frames = frames or {}
    config = opts.policy_config()
    core = build_core_of(Knowledge(client, cache_size=EVAL_CACHE_SIZE),
                         build_policies(plan_model, config, settings.max_plan_steps, chat), config)
    if opts.policy == NEAREST_GOAL:
        return core, NearestGoalCopy(client)
    if opts.policy == ORACLE_MODE_PLAN:
        return core, OracleModePlan(load_train_plans(opts), frames)
    if opts.oracle_grounding:
        return core, OracleFrameKg(plan_model, frames, max_steps=settings.max_plan_steps, config=config)
    if not opts.named_source and opts.policy == PolicyName.KG.value:
        return core, NoNamedSourceKg(plan_model, max_steps=settings.max_plan_steps, config=config)
    return core, core.policy(PolicyName(opts.policy))


async def run_evaluation(opts: EvalOptions, settings: PlannerSettings) -> dict[str, Any]:
    from services.planner.app import chat_client

    check_splits(opts)
    # Patient with the service's admission: on a busy machine `concurrency` episodes can outrun it,
    # and an evaluation should then slow down, not stop (503 `overloaded` is retried for 5 minutes).
    client = AsyncKgApiClient(opts.kg_url, timeout=max(settings.kg_api_timeout, 60.0),
                              retry=RetryPolicy(overload_wait_s=300.0))
    chat = chat_client(settings) if opts.policy == PolicyName.LLM.value else None
    try:
        episodes = load_episodes(opts)  # the data first: a wrong folder is named before any service is asked
        await client.ready()  # fail early and clearly when kg_api is not there
        await check_provenance(client, opts, episodes)  # before the plan model: a leak fails fast
        plan_model = None
        if opts.policy not in (NEAREST_GOAL, ORACLE_MODE_PLAN):
            loaded = await load_plan_model(client, opts.train_split, limit=opts.train_limit)
            refuse_environments(f"the plan model of the graph's {opts.train_split} tasks", Dataset.ALFRED.value,
                                opts.split, loaded.environments)
            plan_model = loaded.model
        frames = gold_frames(opts) if opts.oracle_grounding or opts.policy == ORACLE_MODE_PLAN else {}
        core, policy = build_core(opts, settings, client, plan_model, chat, frames)
        result = await evaluate_async(opts, core, policy, episodes)
        if opts.plans is not None:
            write_plans(opts.plans, episodes, opts.alfred_dir)
        return result
    finally:
        await client.aclose()
        if chat is not None:
            await chat.aclose()
