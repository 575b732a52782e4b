"""`eventkg eval nav`: R2R / REVERIE episodes on the Matterport3D navigation graphs (docs/navigation.md).

For each instruction of the split: the EventNav agent (an action model, optionally the planner
service over HTTP, optionally the backtracking controller) and the three sanity baselines (shortest
path, stop at start, the simulator's random agent) run in `Mp3dGraphEnvironment`; every episode is
scored by the benchmark's own rules (services.agent.metrics). Modes: base (no planner: the whole
instruction is the one subtask), planD / planS / planF (the planner service at `planner_url`).

Records that cannot be run (malformed, unknown scan, a viewpoint missing from the graph, a goal that
cannot be reached) are reported with their file and id, counted in `errors`, and skipped.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from pydantic import Field, model_validator

from evaluation.leak_guard import refuse_environments, refuse_loads
from evaluation.nav_backtracks import BacktrackAudit
from evaluation.nav_episodes_file import NavEpisodeRecord, episode_record, write_episodes
from evaluation.nav_priors import TrainPriors, train_priors
from kg_schema.errors import BadInput, EventKGError
from kg_schema.instructions import RuleExtractor, coarse_goal
from kg_schema.modes import InstructionKind, NavDataset, NavMode, PolicyName, values
from kg_schema.splits import vln_split
from services.agent.action_model import ActionModel
from services.agent.backtracking import BacktrackingController
from services.agent.config import Combine, NavAgentConfig, RReading
from services.agent.environments.detector import DetectorNoise, ObservationKind
from services.agent.environments.mp3d_graph import Mp3dGraphEnvironment, Mp3dWorld, NavEpisode
from services.agent.environments.mp3d_navigation import NAV_MAX_SUBTASKS, Mp3dNavigation, Retry, Rewind
from services.agent.episode import run_episode
from services.agent.heuristic_model import HeuristicActionModel
from services.agent.http_planner import HttpPlanner, WholeInstructionPlanner
from services.agent.metrics import VLN_KEYS, cluster_bootstrap, vln_summary
from services.agent.nav_split import read_episodes, runnable_episodes
from services.agent.plan import Planner
from services.agent.settings import AgentSettings
from services.kg_api.client import KgApiClient, RetryPolicy
from services.kg_api.schemas import LoadRef, StatsResponse

DATASETS = values(NavDataset)
MODES = values(NavMode)
BASELINES = ("shortest", "random", "stop")
MAX_ERRORS_SHOWN = 20


class NavEvalOptions(NavAgentConfig):
    """One `eventkg eval nav` run: the agent's configuration (NavAgentConfig), what it runs on, and
    the experiments' ablations (the paired audit, the ORACLE R), which only presets and config files set."""

    data_dir: Path
    dataset: NavDataset
    split: str
    mode: NavMode = NavMode.BASE
    policy: PolicyName = PolicyName.KG
    model: str | None = Field(default=None, description="heuristic or checkpoint paths; None: EVENTKG_ACTION_MODEL")
    limit: int | None = Field(default=None, ge=0)
    kg_url: str | None = Field(default=None, description="D_avg from the graph's /v1/stats when given")
    planner_url: str | None = Field(default=None, description="plan modes; default EVENTKG_PLANNER_URL")
    seed: int = Field(default=0, description="seed of the random baseline and of the ORACLE R's flips")
    train_split: str = Field(default="train", description="where D_avg and the heuristic's moves-per-clause come from")
    progress: bool = True
    baselines: bool = Field(default=True, description="also run the shortest / random / stop baselines")
    audit: bool = Field(default=False, description="with backtrack: also run each episode without it, paired")
    oracle_r: bool = Field(default=False, description="ORACLE ablation: R read from the goal (evaluation.nav_oracle)")
    oracle_flip: float = Field(default=0.0, ge=0.0, le=1.0,
                               description="with oracle_r: each reading turned over with this probability")
    audit_moves: Path | None = Field(default=None, description="with audit: the paired run's moves, written here")
    instruction: InstructionKind = Field(default=InstructionKind.FULL,
                                         description="full: the dataset's instruction; coarse (R2R): only its goal "
                                         "part (kg_schema.instructions.coarse_goal), the planner must supply the route")
    observation: ObservationKind = Field(default=ObservationKind.ORACLE,
                                         description="the object names the agent sees: the annotations (oracle) "
                                         "or a seeded detector's (services.agent.environments.detector)")
    detector_miss: float = Field(default=0.3, ge=0.0, le=1.0, description="detector: share of objects missed")
    detector_swap: float = Field(default=0.1, ge=0.0, le=1.0,
                                 description="detector: share named as another object of the house")

    @model_validator(mode="after")
    def _experiments(self) -> NavEvalOptions:
        if self.instruction is InstructionKind.COARSE and self.dataset is not NavDataset.R2R:
            raise BadInput(f"instruction coarse cuts an R2R route down to its goal; {self.dataset}'s instructions "
                           "are coarse goals already")
        if self.observation is ObservationKind.ORACLE and (self.detector_miss, self.detector_swap) != (0.3, 0.1):
            raise BadInput("detector_miss / detector_swap set the detector's rates: give observation detector too")
        if self.detector_miss + self.detector_swap > 1:
            raise BadInput(f"detector_miss + detector_swap must be at most 1, got {self.detector_miss} + "
                           f"{self.detector_swap}")
        if self.oracle_flip and not self.oracle_r:
            raise BadInput("oracle_flip turns the ORACLE R's readings over: it needs oracle_r")
        if not self.backtrack and (given := [n for n in ("audit", "oracle_r") if getattr(self, n)]):
            acts = "acts" if len(given) == 1 else "act"
            raise BadInput(f"{', '.join(given)} {acts} only on backtracking, which is off: turn backtrack on too")
        if self.oracle_r and (self.r_reading is not RReading.HEAD or self.ensemble_r is not Combine.MEAN):
            raise BadInput("oracle_r replaces R whatever the model reads: drop r_reading / ensemble_r")
        return self


def graph_stats(kg_url: str) -> StatsResponse:
    """GET /v1/stats, patient with the service's admission: on a busy machine the 503 `overloaded`
    of a loaded kg_api is waited out (up to 5 minutes), not taken for an outage."""
    with KgApiClient(kg_url, timeout=60, retry=RetryPolicy(overload_wait_s=300.0)) as client:
        try:
            return client.stats()
        except EventKGError as exc:
            raise EventKGError(f"kg_api at {kg_url}: /v1/stats failed: {exc}") from exc


def graph_d_avg(kg_url: str, dataset: str) -> float | None:
    """The graph's D_avg from kg_api GET /v1/stats (None when it has none for the dataset)."""
    stats = graph_stats(kg_url).datasets.get(dataset)
    value = stats.d_avg if stats is not None else None
    return float(value) if value is not None and value > 0 else None


# --- the run ---

def _summary(rows: list[dict[str, Any]], backtracks: int = 0, replans: int = 0) -> dict[str, Any]:
    if not rows:
        return {"episodes": 0, **{k.lower(): None for k in VLN_KEYS}, "backtracks": backtracks, "replans": replans}
    s = vln_summary(rows)
    return {"episodes": s["episodes"], "sr": s["SR"], "spl": s["SPL"], "ne": s["NE"], "tl": s["TL"],
            "osr": s["OSR"], "backtracks": backtracks, "replans": replans}


def _by_scan(rows: list[dict[str, Any]], scans: list[str]) -> dict[str, Any]:
    """SR per scan, and a 95% bootstrap interval of SR over scans (the houses are the unit that
    varies between splits: a held-out split has only a few)."""
    by: dict[str, list[float]] = {}
    for row, scan in zip(rows, scans, strict=True):
        by.setdefault(scan, []).append(float(row["SR"]))
    interval = cluster_bootstrap([float(r["SR"]) for r in rows], scans)
    return {"sr_by_scan": {s: {"episodes": len(v), "sr": sum(v) / len(v)} for s, v in sorted(by.items())},
            "sr_scan_interval": list(interval) if interval is not None else None}


def make_model(name: str, moves_per_clause: float, dataset: str = "r2r", ensemble_r: str = "mean",
               ensemble_s: str = "mean") -> ActionModel:
    """`heuristic`, the path of a learned checkpoint (`eventkg train action-model --out PATH`), or
    several comma-separated paths (an ensemble: action probabilities averaged, S and R combined by
    `ensemble_s` / `ensemble_r`, which need an ensemble unless they are the mean)."""
    if "," not in name and (ensemble_r, ensemble_s) != ("mean", "mean"):
        raise BadInput(f"ensemble_r / ensemble_s combine an ensemble's members: give --model several "
                       f"comma-separated checkpoints, not {name!r}")
    if name == "heuristic":
        return HeuristicActionModel(moves_per_clause=moves_per_clause)
    if "," in name:
        from services.agent.nav_model.model import EnsembleActionModel

        return EnsembleActionModel.load([Path(p.strip()) for p in name.split(",") if p.strip()], dataset,
                                        r_combine=ensemble_r, s_combine=ensemble_s)
    if name.endswith(".pt") or Path(name).exists():
        from services.agent.nav_model.model import LearnedActionModel

        return LearnedActionModel.load(Path(name), dataset)
    raise BadInput(f"action model {name!r} is not available: use heuristic or the path of a checkpoint "
                   "written by eventkg train action-model")


@dataclass(frozen=True)
class BacktrackRule:
    """Where a backtrack returns to, and when R is judged (None: every move, no limit)."""

    name: str
    retry: str
    max_step: int | None = None
    max_backtracks: int | None = None


BACKTRACK_RULES = {
    "paper": BacktrackRule("paper", Retry.START.value),
    # REVERIE: R, trained on the 3-6 edge annotated paths, falls below any x on the target search's
    # later moves (mean 0.10 on move 7), so the paper's rule fires on course and cascades (R2R val_seen
    # unaffected; REVERIE hold-out 7.5 against 19.0 without). Judged only on a subtask's first two
    # moves, once per episode, retried without revisiting: the hold-out tied (19.0, 9 won / 9 lost),
    # val_seen 16.5 -> 17.5 (docs/experiments.md).
    "cautious": BacktrackRule("cautious", Retry.UNVISITED.value, max_step=2, max_backtracks=1),
}


def backtrack_rule(opts: NavEvalOptions, learned: bool) -> BacktrackRule:
    """The rule as asked, else cautious for a learned model on REVERIE and the paper's otherwise; an
    explicit retry or limit overrides the rule's."""
    name = opts.backtrack_rule or ("cautious" if learned and opts.dataset == "reverie" else "paper")
    rule = BACKTRACK_RULES[name]
    return BacktrackRule(name, opts.retry or rule.retry,
                         rule.max_step if opts.backtrack_max_step is None else opts.backtrack_max_step,
                         rule.max_backtracks if opts.max_backtracks is None else opts.max_backtracks)


def done_gate(opts: NavEvalOptions, learned: bool) -> bool:
    """Whether the agent ends its goal only with the target in view: as asked, else on for a learned
    model on REVERIE (its S otherwise ends the search after the train paths' 4-6 moves; the train
    hold-out chose it in base mode, +4.9 SR, and in plan modes, planD +3.5: docs/navigation.md)."""
    if opts.done_needs_target is None:
        return learned and opts.dataset == "reverie"
    if opts.done_needs_target and not learned:
        raise BadInput("--done-needs-target needs a learned model (--model PATH[,PATH...])")
    return opts.done_needs_target


def _warm(model: ActionModel, episodes: list[NavEpisode]) -> None:
    """Embed every text the learned model will read in one batch (instructions and their pieces)."""
    warm = getattr(model, "warm", None)
    if warm is None:
        return
    extractor = RuleExtractor()
    texts = {ep.instruction for ep in episodes}
    texts.update(p.strip() for ep in episodes for p in extractor.split(ep.instruction) if p.strip())
    warm(sorted(texts))
    knowledge = getattr(model, "end_knowledge", None)
    if knowledge is not None and hasattr(knowledge, "prefetch"):
        knowledge.prefetch(sorted(texts))   # the graph's answers for the same texts, in batches


def _agent_model(opts: NavEvalOptions, model_name: str, moves_per_clause: float,
                 env: Mp3dGraphEnvironment) -> tuple[ActionModel, bool, bool]:
    """The action model as the options set it up: (model, learned, target gate on)."""
    model = make_model(model_name, moves_per_clause, opts.dataset, opts.ensemble_r, opts.ensemble_s)
    learned = hasattr(model, "done_needs_target")
    gate = done_gate(opts, learned)
    if gate:
        model.done_needs_target = True  # type: ignore[attr-defined]  # a learned model (hasattr above)
    if opts.r_reading != "head":
        if not learned:
            raise BadInput(f"r_reading {opts.r_reading} reads a learned model's policy: give --model a checkpoint")
        model.r_reading = opts.r_reading  # type: ignore[attr-defined]  # a learned model (hasattr above)
    model = _with_end_knowledge(model, opts)
    if opts.oracle_r:
        from evaluation.nav_oracle import OracleR
        model = OracleR(model, env, opts.oracle_flip, opts.seed)
    return model, learned, gate


def _with_end_knowledge(model: ActionModel, opts: NavEvalOptions) -> ActionModel:
    """The graph's expected end objects for the learned model: as a weight on its choices
    (`end_weight`) and as the inputs of a checkpoint trained with graph features. Only where the
    graph reaches the agent (planS, planF), so base and planD stay the rows without it."""
    from services.agent.end_knowledge import GraphEndKnowledge

    reads = bool(getattr(model, "reads_graph", False))
    if opts.end_weight <= 0 and not reads:
        return model
    what = "end_weight" if opts.end_weight > 0 else f"the checkpoint {opts.model} (trained with --graph-features)"
    if opts.mode not in (NavMode.PLAN_S, NavMode.PLAN_F):
        twin = "; its base and planD rows are its twin's, trained without --graph-features" if reads else ""
        raise BadInput(f"{what} reads the graph, which mode {opts.mode.value} does not: use planS or planF{twin}")
    if not hasattr(model, "end_knowledge"):
        raise BadInput("end_weight weighs a learned model's choices: give --model a checkpoint")
    if not opts.kg_url:
        raise BadInput(f"{what} asks kg_api for the expected end objects: give --kg-url")
    model.end_knowledge = GraphEndKnowledge(opts.kg_url, opts.dataset, fused=opts.mode is NavMode.PLAN_F, k=opts.k)
    model.end_weight = opts.end_weight  # type: ignore[attr-defined]
    return model


def _members(model: ActionModel) -> list[Any]:
    """The learned checkpoints behind a model: an ensemble's members, one model, or none (heuristic)."""
    inner = getattr(model, "model", model)          # the ORACLE R wraps the model it reads
    return list(getattr(inner, "members", None) or ([inner] if hasattr(inner, "checkpoint") else []))


def trained_on(model: ActionModel, dataset: str, split: str, instr_ids: Iterable[str]) -> int:
    """How many of `instr_ids` a learned model (any member of an ensemble) trained on, by the
    `episode_ids` its checkpoint's card lists for `split`: figures over those are held-in, not
    held-out (a hold-out run, `--split train --limit N` against `--holdout N`, has none)."""
    ids: set[str] = set()
    for member in _members(model):
        card = member.checkpoint.card
        if vln_split(str(card.get("split", ""))) == vln_split(split):
            ids.update(card.get("episode_ids", {}).get(dataset, []))
    return sum(i in ids for i in instr_ids)


def graph_loads(kg_url: str) -> list[LoadRef]:
    """Every (:Load) of the graph behind a kg_api (GET /v1/stats), the leak guard's input."""
    return list(graph_stats(kg_url).loads)


def refuse_leaks(opts: NavEvalOptions, priors: TrainPriors, model: ActionModel, model_name: str,
                 graphs: Iterable[str]) -> None:
    """An evaluation on held-out houses refuses priors, checkpoints and graphs built in one of them
    (evaluation.leak_guard); a checkpoint trained on the evaluated split's records is counted
    instead (`trained_on`), as a hold-out check may do that on purpose."""
    refuse_environments(f"the priors of --train-split {opts.train_split}", opts.dataset, opts.split,
                        priors.environments)
    paths = [p.strip() for p in model_name.split(",") if p.strip()]
    for path, member in zip(paths, _members(model), strict=False):
        refuse_environments(f"checkpoint {path}", opts.dataset, opts.split, member.checkpoint.card.get("environments"))
    for url in dict.fromkeys(graphs):
        refuse_loads(graph_loads(url), DATASETS, opts.split, url)


def run_nav_evaluation(opts: NavEvalOptions, settings: AgentSettings | None = None,
                       trajectories: Path | None = None, audit_moves: Path | None = None,
                       episodes_file: Path | None = None) -> dict[str, Any]:
    """Run the split (see the module docstring); `trajectories` receives the agent's paths in the
    benchmarks' result format (headings and elevations are written as 0: the scripts read only the
    viewpoints); with the paired audit, `audit_moves` receives the run without backtracking's moves
    (`BacktrackAudit.moves`: instr_id, move index, viewpoint, R, closer, on course, success);
    `episodes_file` receives every episode whole (evaluation.nav_episodes_file)."""
    audit_moves = audit_moves or opts.audit_moves
    if audit_moves is not None and not (opts.backtrack and opts.audit):
        raise BadInput("audit_moves needs backtrack and audit (the moves are those of the paired run without "
                       "backtracking)")
    for out_file in (trajectories, audit_moves, episodes_file):
        if out_file is not None and not Path(out_file).parent.is_dir():
            raise BadInput(f"{out_file}: its folder does not exist (checked before the run, not after it)")
    from evaluation.nav_baselines import run_random, run_shortest, run_stop
    from services.agent.settings import get_agent_settings

    settings = settings or get_agent_settings()
    started = time.perf_counter()
    episodes, errors = read_episodes(opts.data_dir, opts.dataset, opts.split)
    if opts.instruction is InstructionKind.COARSE:
        episodes = [replace(ep, instruction=coarse_goal(ep.instruction)) for ep in episodes]
    world = Mp3dWorld(opts.data_dir)
    detector = (DetectorNoise(opts.detector_miss, opts.detector_swap, opts.seed).for_world(world)
                if opts.observation is ObservationKind.DETECTOR else None)
    env = Mp3dGraphEnvironment(world, max_moves=settings.max_moves if opts.max_moves is None else opts.max_moves,
                               walk_back_in_budget=opts.walk_back_in_budget, detector=detector)
    priors = train_priors(Path(opts.data_dir), opts.dataset, opts.train_split)
    d_avg, d_avg_source = priors.d_avg, f"{opts.train_split} split (project reader)"
    if opts.kg_url:
        from_graph = graph_d_avg(opts.kg_url, opts.dataset)
        if from_graph is not None:
            d_avg, d_avg_source = from_graph, f"kg_api {opts.kg_url} /v1/stats"
    model_name = opts.model or settings.action_model
    model, learned, gate = _agent_model(opts, model_name, priors.moves_per_clause, env)
    rule = backtrack_rule(opts, learned)
    threshold = settings.backtrack_threshold if opts.threshold is None else opts.threshold
    controller = BacktrackingController(window=settings.window(opts.dataset, d_avg),
                                        threshold=threshold, backtracking=opts.backtrack,
                                        max_step=rule.max_step, by_move=opts.threshold_by_move)
    audit = BacktrackAudit() if opts.backtrack else None
    unpaired = controller.judging_s_only() if opts.backtrack and opts.audit else None
    http: HttpPlanner | None = None
    planner: Planner = WholeInstructionPlanner()
    graphs = [opts.kg_url] if opts.kg_url else []
    if opts.mode != "base":
        http = HttpPlanner(opts.planner_url or settings.planner_url, opts.dataset, opts.mode, opts.policy, k=opts.k)
        ready = http.ready()
        graphs += [u for u in [ready.get("checks", {}).get("kg_api_url")] if u and u != "unknown"]
        planner = http
    try:
        refuse_leaks(opts, priors, model, model_name, graphs)
    except BadInput:
        if http is not None:
            http.close()
        raise
    runnable = runnable_episodes(episodes, env, errors, opts.limit)

    # REVERIE episodes whose target is not among the goal viewpoint's boxes can never succeed (154 of
    # the 10,466 train instructions, none of val_seen): run and counted, and said so in the output.
    target_unseen = [ep.instr_id for ep in runnable
                     if ep.obj_id is not None and not world.target_visible(ep.scan, ep.path[-1], ep.obj_id)]
    held_in = trained_on(model, opts.dataset, opts.split, (ep.instr_id for ep in runnable))
    _warm(model, runnable)
    agent_rows: list[dict[str, Any]] = []
    paths: list[dict[str, Any]] = []
    records: list[NavEpisodeRecord] = []
    base_rows: dict[str, list[dict[str, Any]]] = {b: [] for b in BASELINES}
    unpaired_rows: list[dict[str, Any]] = []
    scans: list[str] = []
    backtracks = replans = rewinds = rewind_moves = 0
    stops: dict[str, int] = {}
    navigation = Mp3dNavigation(env, model, retry=Retry(rule.retry), restore_heading=opts.restore_heading,
                                least_sure_below=opts.least_sure_below, rewind=Rewind(opts.rewind))
    plain = Mp3dNavigation(env, model, rewind=Rewind(opts.rewind))  # the paired run without backtracking
    iterator: Any = runnable
    if opts.progress:
        from tqdm import tqdm
        iterator = tqdm(runnable, desc=f"nav {opts.dataset} {opts.split} {opts.mode}", unit="ep")
    try:
        for ep in iterator:
            try:
                result = run_episode(planner, navigation, ep, controller, max_subtasks=NAV_MAX_SUBTASKS,
                                     max_backtracks=rule.max_backtracks)
            except BadInput as exc:
                errors.append(f"{ep.file}: {ep.instr_id}: {exc}")
                continue
            if audit is not None:
                without = (run_episode(planner, plain, ep, unpaired, max_subtasks=NAV_MAX_SUBTASKS)
                           if unpaired is not None else None)
                audit.add(ep, env, result, without)
                if without is not None:
                    unpaired_rows.append(without.metrics)
            agent_rows.append(result.metrics)
            scans.append(ep.scan)
            paths.append({"instr_id": ep.instr_id, "trajectory": [[vp, 0.0, 0.0] for vp in result.trajectory]})
            if episodes_file is not None:
                records.append(episode_record(ep, result))
            backtracks += result.backtracks
            replans += result.replans
            stops[result.stopped_by.value] = stops.get(result.stopped_by.value, 0) + 1
            rewinds += result.rewound > 0
            rewind_moves += result.rewound
            if opts.baselines:
                base_rows["shortest"].append(run_shortest(env, ep))
                base_rows["random"].append(run_random(env, ep, opts.seed))
                base_rows["stop"].append(run_stop(env, ep))
    finally:
        if http is not None:
            http.close()

    if trajectories is not None:
        _write_json(Path(trajectories), paths)
    if episodes_file is not None:
        write_episodes(Path(episodes_file), records)
    out: dict[str, Any] = {
        **_summary(agent_rows, backtracks, replans),
        **_by_scan(agent_rows, scans),
        "baselines": {b: _summary(rows) for b, rows in base_rows.items()} if opts.baselines else {},
        "dataset": opts.dataset, "split": vln_split(opts.split), "mode": opts.mode,
        "policy": opts.policy if opts.mode != "base" else None, "model": model.name,
        "model_source": model_name,
        "backtrack": opts.backtrack, "window": controller.window, "threshold": controller.threshold,
        "threshold_by_move": None if controller.by_move is None else list(controller.by_move),
        "d_avg": round(d_avg, 4), "d_avg_source": d_avg_source,
        "moves_per_clause": round(priors.moves_per_clause, 4), "max_moves": env.max_moves,
        "environment": env.name, "instruction": opts.instruction.value,
        "observation": opts.observation.value, "stopped_by": stops,
        "walk_back_in_budget": env.walk_back_in_budget,
        "backtrack_rule": rule.name, "retry": rule.retry, "least_sure_below": opts.least_sure_below,
        "restore_heading": opts.restore_heading, "done_needs_target": gate,
        "oracle_r": opts.oracle_r, "oracle_flip": opts.oracle_flip, "r_reading": opts.r_reading,
        "rewind": opts.rewind, "rewinds": rewinds, "rewind_moves": rewind_moves,
        "ensemble_r": opts.ensemble_r, "ensemble_s": opts.ensemble_s,
        "backtrack_max_step": rule.max_step, "max_backtracks": rule.max_backtracks,
        "errors": len(errors), "error_samples": errors[:MAX_ERRORS_SHOWN],
        "trained_on_episodes": held_in,
        "target_unseen_at_goal": len(target_unseen), "target_unseen_samples": target_unseen[:MAX_ERRORS_SHOWN],
        # Records of the train split the priors (D_avg, moves per clause) could not read.
        "train_split_errors": len(priors.skipped), "train_split_error_samples": list(priors.skipped[:MAX_ERRORS_SHOWN]),
        "seconds": round(time.perf_counter() - started, 1),
        "config": opts.model_dump(mode="json", exclude={"progress"}),
    }
    if audit is not None:
        if audit_moves is not None:
            _write_json(Path(audit_moves), audit.moves())
        out["backtrack_audit"] = audit.as_dict(paired=unpaired is not None)
        if unpaired is not None:
            out["backtrack_audit"]["paired"]["without_backtracking"] = _summary(unpaired_rows)
    if http is not None:
        out["planner_calls"] = http.calls
        out["planner_fallbacks"] = http.fallbacks
    return out


def _write_json(path: Path, value: Any) -> None:
    try:
        path.write_text(json.dumps(value))
    except OSError as exc:
        raise BadInput(f"{path}: cannot write it: {exc.strerror or exc}") from None


def format_table(result: dict[str, Any]) -> str:
    """The result as a small table: the agent's row, then the baselines'."""
    agent = f"eventnav {result['model']} {result['mode']}" + (" +backtrack" if result["backtrack"] else "")
    rows = [(agent, result)] + [(f"baseline {b}", result["baselines"][b]) for b in BASELINES
                                if b in result.get("baselines", {})]

    def pct(v: float | None) -> str:
        return "-" if v is None else f"{100 * v:.1f}"

    def num(v: float | None) -> str:
        return "-" if v is None else f"{v:.2f}"

    lines = [f"{result['dataset']} {result['split']}: {result['episodes']} episodes on {result['environment']}",
             f"{'agent':<34}{'TL':>7}{'NE':>7}{'SR':>7}{'SPL':>7}{'OSR':>7}{'backtr':>8}{'replan':>8}"]
    for name, r in rows:
        lines.append(f"{name:<34}{num(r['tl']):>7}{num(r['ne']):>7}{pct(r['sr']):>7}{pct(r['spl']):>7}"
                     f"{pct(r['osr']):>7}{r['backtracks']:>8}{r['replans']:>8}")
    lines.append(f"W {result['window']} (D_avg {result['d_avg']} from {result['d_avg_source']}), "
                 f"max moves {result['max_moves']} (walks back {'in' if result['walk_back_in_budget'] else 'not in'} "
                 f"it), stopped by {result['stopped_by']}")
    if result["backtrack"]:
        step = result["backtrack_max_step"]
        most = result["max_backtracks"]
        by_move = result.get("threshold_by_move")
        x = result["threshold"] if by_move is None else f"by move {','.join(f'{v:g}' for v in by_move)}"
        if result.get("r_reading", "head") != "head":
            x = f"{x} on R read from the {result['r_reading']}"
        lines.append(f"backtrack rule {result['backtrack_rule']}: x {x}, retry {result['retry']}, "
                     f"R judged on {'every move' if step is None else f'the first {step} moves'} of a subtask, "
                     f"{'no limit' if most is None else f'at most {most}'} per episode")
        if result.get("oracle_r"):
            flip = f", each reading turned over with probability {result['oracle_flip']:g}" if result.get(
                "oracle_flip") else ""
            lines.append("ORACLE R: read from the goal (high after a move closer to the gold path's end"
                         f"{flip}), not the model's: a bound, not a result")
    if result["rewind"] != "off":
        lines.append(f"rewind {result['rewind']} at an unfinished last subtask: {result['rewinds']} episodes, "
                     f"{result['rewind_moves']} moves walked back")
    audit = result.get("backtrack_audit")
    if audit:
        lines.append(f"backtracks: {audit['on_course']} of {audit['backtracks']} fired with the attempt closer to "
                     f"the goal, {audit['walked_back_moves']} moves walked back, reasons {audit['reasons']}")
        if "paired" in audit:
            pair = audit["paired"]
            lines.append(f"paired with no backtracking: {pair['recovered']} recovered, {pair['broken']} broken "
                         f"(net {pair['net']:+d}) of {pair['episodes_with_backtracks']} episodes that backtracked")
    if result.get("observation") == ObservationKind.DETECTOR.value:
        cfg = result.get("config", {})
        lines.append(f"object names through a seeded detector: {cfg.get('detector_miss')} missed, "
                     f"{cfg.get('detector_swap')} swapped for another object of the house; SR reads the boxes")
    elif result["dataset"] == "reverie":
        lines.append("REVERIE: object names come from the oracle BBox annotations, and SR tests the same boxes")
    if result["errors"]:
        lines.append(f"{result['errors']} records skipped:")
        lines += [f"  {e}" for e in result["error_samples"]]
    if result.get("trained_on_episodes"):
        lines.append(f"{result['trained_on_episodes']} of the {result['episodes']} episodes are ones the model was "
                     "trained on (its card's episode_ids): these are held-in figures")
    if result.get("target_unseen_at_goal"):
        lines.append(f"{result['target_unseen_at_goal']} episodes cannot succeed: their target is not among the "
                     f"goal viewpoint's boxes (e.g. {', '.join(result['target_unseen_samples'][:3])})")
    if result.get("train_split_errors"):
        lines.append(f"{result['train_split_errors']} records of the train split skipped for D_avg:")
        lines += [f"  {e}" for e in result["train_split_error_samples"]]
    lines.append(f"{result['seconds']} s")
    return "\n".join(lines)
