"""The kg policy: no LLM; the next subtask is chosen among what the graph says comes next.

ALFRED: the goal is grounded (task type and objects), the plan model proposes the next subgoals by
composing concept transitions and the location prior, the retrieved successors (L) are mixed in by
their similarity-weighted counts, and the chains of the k train tasks with the closest goals vote
(kNN plan transfer: each chain abstracted to roles, re-instantiated with this goal's objects):
score = (1 - w - v) P_model + w P_graph + v P_chains. The end token says when the task is done.
Without a plan model the choice is the retrieved successor with the highest similarity-weighted
count that does not repeat the last subtask, and the task is done when nothing followed.
R2R/REVERIE (navigation): the plan is the instruction decomposed by the project's rule extractor;
the similar tasks' route steps may expand a coarse instruction's first piece, and the graph's
successors replace a failed piece on re-plan (`_decompose`). planD (no graph) is the
stated trivial baseline for ALFRED: a fixed recipe per grounded task type.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict
from functools import lru_cache

from kg_schema.graph import Dataset
from kg_schema.instructions import RuleExtractor
from kg_schema.records import Subgoal, Subtask
from services.planner.alfred.grounding import STATED_TYPES, TaskFrame, ground
from services.planner.alfred.neighbours import (
    agreed_roles,
    fill_roles,
    role_hints,
    same_type,
    unanimous_type,
    word_hints,
)
from services.planner.alfred.plan_model import AlfredPlanModel
from services.planner.alfred.recipe import next_from_recipe
from services.planner.alfred.roles import GOTO, Roles, abstract, abstract_plan, instantiate, roles_of_plan
from services.planner.alfred.templates import describe
from services.planner.alfred.vocabulary import Vocabulary
from services.planner.policies.base import Decision, PlanContext, SimilarPlan, candidate_step
from services.planner.policies.kg_config import KgPolicyConfig
from services.planner.policies.nav_route import content_words, route_steps
from services.planner.schemas import Candidate, PlanMode

__all__ = ["KgPolicy", "chain_votes"]
MAX_REPEATS = 3


class KgPolicy:
    name = "kg"

    def __init__(self, plan_model: AlfredPlanModel | None = None, max_steps: int = 30,
                 config: KgPolicyConfig | None = None, **knobs: float | int | bool) -> None:
        """`knobs` override fields of `config` (the defaults when None): `KgPolicy(model, goal_k=0)`."""
        config = KgPolicyConfig(**{**(config or KgPolicyConfig()).model_dump(), **knobs})
        self.config = config
        self.plan_model = plan_model
        self.max_steps = max_steps
        self.graph_weight = config.graph_weight
        self.chain_weight = config.chain_weight
        self.goal_k = config.goal_k
        self.similar_parts = frozenset(config.similar_parts)
        self.scene_k = config.scene_k
        self.scene_vote = config.scene_vote
        self.scene_share = config.scene_share
        self.source_every_fetch = config.source_every_fetch
        self.route_k, self.route_steps = config.route_k, config.route_steps
        self.route_max_pieces = config.route_max_pieces
        self._default_vocabulary = Vocabulary.default()

    async def decide(self, ctx: PlanContext, candidates: Sequence[Candidate]) -> Decision:
        return self.choose(ctx, candidates)

    def choose(self, ctx: PlanContext, candidates: Sequence[Candidate]) -> Decision:
        """Synchronous core (no I/O): also the LLM policy's fallback."""
        if len(ctx.history) >= self.max_steps:
            return Decision(None)
        if ctx.dataset is Dataset.ALFRED:
            if ctx.mode is PlanMode.PLAN_D:
                return self._recipe(ctx)
            if self.plan_model is not None:
                return self._alfred(ctx, self.plan_model, candidates)
        if ctx.dataset in (Dataset.R2R, Dataset.REVERIE):
            return self._decompose(ctx, candidates)
        return self._by_counts(ctx, candidates)

    def frame(self, ctx: PlanContext, model: AlfredPlanModel) -> TaskFrame:
        """The goal read in ALFRED's terms, with what its `goal_k` most similar train tasks used
        (`alfred/neighbours.py`: their unanimous task type; of those of the goal's type, word and role
        hints, unsaid roles and the knife, a majority's role); the evaluation's oracle-grounding
        ablation overrides it."""
        frame = model.ground(ctx.task, ctx.scene)
        if self.goal_k <= 0 or not ctx.similar:
            return frame
        # With the scene known, only its tasks read the goal: the scene's own word priors beat other
        # scenes' usage.
        similar = [p for p in ctx.similar if p.scene == ctx.scene] if ctx.scene is not None else ctx.similar
        # The goal_k most similar tasks, all of one task type, overrule the type read from the words,
        # unless the words name the transformation (heat, cool, clean, look at): that is explicit.
        parts = self.similar_parts
        voted = (unanimous_type(similar, self.goal_k)
                 if "type" in parts and frame.task_type not in STATED_TYPES else None)
        if voted is not None and voted != frame.task_type:
            frame = model.ground(ctx.task, ctx.scene, task_type=voted)
        neighbours = same_type(similar, frame.task_type, self.goal_k)
        if not neighbours:
            return frame
        read = (model.ground(ctx.task, ctx.scene, word_hints(neighbours), role_hints(neighbours), frame.task_type)
                if "hints" in parts else frame)
        if "fill" in parts:
            read = fill_roles(read, neighbours)
        # A role the goal names is overruled only by a majority of the neighbours' similarity mass.
        return agreed_roles(read, neighbours) if "agree" in parts else read

    def scenes(self, ctx: PlanContext, model: AlfredPlanModel, frame: TaskFrame) -> list[tuple[str, float]]:
        """Without a given scene, the `scene_k` likeliest train scenes (`alfred/scenes.py`): from the
        goal's classes, and from the similar tasks' scenes when they read the goal (goal_k > 0)."""
        if ctx.scene is not None or self.scene_k <= 0:
            return []
        classes = [c for c in (frame.obj, frame.recep, frame.mrecep, frame.toggle, frame.source) if c]
        neighbours = ctx.similar if self.goal_k > 0 else ()
        return model.scenes.posterior(classes, neighbours, self.scene_k, self.scene_vote)

    def _recipe(self, ctx: PlanContext) -> Decision:
        frame = ground(ctx.task, self._default_vocabulary)
        subgoal = next_from_recipe(frame, ctx.subgoals)
        if subgoal is not None and any(_same(subgoal, f) for f in ctx.failures):
            subgoal = None  # the recipe has no second idea
        step = Subtask(describe(*subgoal), subgoal[0], subgoal[1]) if subgoal else None
        return Decision(step, grounding=asdict(frame))

    def _alfred(self, ctx: PlanContext, model: AlfredPlanModel, candidates: Sequence[Candidate]) -> Decision:
        frame = self.frame(ctx, model)
        graph = {(c.action, tuple(c.args or ())): c for c in candidates if c.action}
        scores: dict[Subgoal | None, float] = {}
        w, v = self.graph_weight, self.chain_weight
        scenes = self.scenes(ctx, model, frame)
        for proposal in model.propose(frame, ctx.subgoals, ctx.scene, n=8, scenes=scenes,
                                       scene_share=self.scene_share, source_every_fetch=self.source_every_fetch):
            scores[proposal.subgoal] = (1 - w - v) * proposal.probability
        for key, c in graph.items():
            scores[key] = scores.get(key, 0.0) + w * c.score
        if v > 0 and ctx.similar:
            votes = chain_votes(ctx.similar, model.roles_for(frame, ctx.subgoals, ctx.scene), ctx.subgoals)
            for sub, p in votes.items():
                scores[sub] = scores.get(sub, 0.0) + v * p
        if ctx.failures:
            scores = {k: v for k, v in scores.items() if k is None or not any(_same(k, f) for f in ctx.failures)}
        # No ALFRED plan does one subgoal more than three times: a fourth is a loop (e.g. a chain
        # backed off to its last token), so it is never chosen.
        done = Counter(ctx.subgoals)
        scores = {k: v for k, v in scores.items() if k is None or done[k] < MAX_REPEATS}
        grounding = asdict(frame)
        if not scores:
            return Decision(None, grounding=grounding)
        best = max(scores, key=lambda k: (scores[k], k is None, str(k)))
        if best is None:
            return Decision(None, grounding=grounding)
        known = graph.get(best)
        text = known.text if known is not None else describe(*best)
        return Decision(Subtask(text, best[0], best[1]), grounding=grounding)

    def _by_counts(self, ctx: PlanContext, candidates: Sequence[Candidate]) -> Decision:
        last = ctx.history[-1] if ctx.history else None
        for c in candidates:  # already ranked by similarity-weighted count
            step = candidate_step(c)
            repeats = last is not None and step.same_as(last)
            if repeats or any(step.same_as(f) for f in ctx.failures):
                continue
            return Decision(step)
        return Decision(None)


    def _decompose(self, ctx: PlanContext, candidates: Sequence[Candidate]) -> Decision:
        """R2R/REVERIE: the instruction's own sub-instructions (the project's rule extractor), in order;
        each history step stands for the piece it was planned for (a merged step for all it merged),
        whatever its wording.
        In planS/planF with `route_k`, a coarse instruction's first piece is walked after the route steps
        its similar train tasks took (`nav_route.route_steps`), as one step ("route, piece").
        On re-plan the failed piece is replaced: in planS/planF by the retrieved successor (L) sharing
        the most words with it (ties by score), then by the piece itself if it was tried only expanded,
        else (planD, or no candidate shares a word) by the failed piece joined with the next one, so the
        agent retries with more of the route in view; with nothing left, done."""
        pieces = _pieces(ctx.task)
        i = _position(pieces, ctx.history)
        if i >= len(pieces):
            return Decision(None)
        step = Subtask(pieces[i])
        if not ctx.failures:
            if i == 0 and ctx.similar and self.route_k > 0 and len(pieces) <= self.route_max_pieces:
                route = route_steps(ctx.task, pieces, ctx.similar, self.route_k, self.route_steps)
                if route:
                    return Decision(Subtask(", ".join([*route, pieces[0]])))
            return Decision(step)
        failed = list(ctx.failures)
        target = content_words(pieces[i])
        best, best_key = None, (0.0, 0.0)
        for c in candidates:
            cand = candidate_step(c)
            if any(cand.same_as(f) for f in failed) or cand.same_as(step):
                continue
            overlap = len(target & content_words(c.text)) / max(1, len(target))
            if overlap > 0 and (overlap, c.score) > best_key:
                best, best_key = cand, (overlap, c.score)
        if best is not None:
            return Decision(best)
        if not any(step.same_as(f) for f in failed):
            return Decision(step)
        for j in range(i + 1, len(pieces)):
            merged = Subtask(", ".join(pieces[i:j + 1]))
            if not any(merged.same_as(f) for f in failed):
                return Decision(merged)
        return Decision(None)


def _position(pieces: Sequence[str], history: Sequence[Subtask]) -> int:
    """How many pieces the history covers: a step merging pieces i..j covers them all, any other one."""
    pos = 0
    for h in history:
        merged = next((j for j in range(len(pieces), pos + 1, -1)
                       if h.text.strip().lower() == ", ".join(pieces[pos:j]).lower()), None)
        pos = merged if merged is not None else pos + 1
    return pos


@lru_cache(maxsize=4096)
def _pieces(task: str) -> tuple[str, ...]:
    return tuple(p for p in (s.strip() for s in RuleExtractor().split(task)) if p) or (task.strip(),)


def chain_votes(similar: Sequence[SimilarPlan], roles: Roles,
                history: Sequence[Subgoal]) -> dict[Subgoal | None, float]:
    """What the similar tasks did next, as a distribution over this goal's subgoals (None: the end).

    Each chain is abstracted to role tokens with its own roles; a chain whose prefix is this
    history's (same tokens, navigation targets aside) votes, with its similarity, for its next token
    instantiated with this goal's roles. A navigation target is mapped through the role it played
    (where the chain took its object, this goal takes ours) or kept as the place it named."""
    done = tuple(abstract(s, roles) for s in history)
    ours = roles.by_role()
    weights: dict[Subgoal | None, float] = {}
    for plan in similar:
        theirs = roles_of_plan(plan.task_type, plan.plan)
        tokens = abstract_plan(plan.plan, theirs)
        i = len(done)
        if tokens[:i] != done:
            continue
        nxt: Subgoal | None
        if i == len(tokens):
            nxt = None
        elif plan.plan[i][0] == GOTO and plan.plan[i][1]:
            target = plan.plan[i][1][0]
            role = next((r for r, value in theirs.by_role().items() if value == target), None)
            place = ours.get(role) if role is not None else target
            if place is None:
                continue
            nxt = (GOTO, (place,))
        else:
            nxt = instantiate(tokens[i], roles)
            if nxt is None:
                continue
        weights[nxt] = weights.get(nxt, 0.0) + plan.score
    total = sum(weights.values())
    return {k: w / total for k, w in weights.items()} if total > 0 else {}


def _same(subgoal: Subgoal, step: Subtask) -> bool:
    return step.subgoal is not None and Subtask("", subgoal[0], subgoal[1]).same_as(step)
