"""Which train scene (FloorPlan<n>) a goal is likely set in, when the request does not say.

The first navigation target of an ALFRED plan is where the object lies, and that depends on the scene
(docs/evaluation.md): with the scene given, HLP rises by about 4 points. A goal-only planner can still
guess it from two kinds of evidence the graph holds (every train Task carries its scene):
- the goal's classes: which scenes' train plans touch every class this goal names (a scene without a
  fridge holds no "chill in the fridge" task), a naive-Bayes score over the scene's plans;
- the similar train goals (kg_api's task index): annotators describe the same room alike ("the
  counter left of the stove"), so a neighbour's scene is a vote, weighted by its similarity.
The answer is a short distribution over scenes; the plan model mixes its scene-conditioned location
prior over it (`AlfredPlanModel.propose(scenes=...)`) instead of trusting one guess.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence

from kg_schema.records import Subgoal
from services.planner.policies.base import SimilarPlan

SMOOTHING = 0.5  # add-alpha for a class never seen in a scene's plans: rare, not impossible


class ScenePrior:
    """Per scene: how many train plans it has and how many of them touch each class."""

    def __init__(self) -> None:
        self.plans: Counter[str] = Counter()
        self.with_class: defaultdict[str, Counter[str]] = defaultdict(Counter)

    def add(self, scene: str | None, plan: Sequence[Subgoal]) -> None:
        if not scene:
            return
        self.plans[scene] += 1
        for name in {a for _, args in plan for a in args}:
            self.with_class[scene][name] += 1

    def log_likelihood(self, scene: str, classes: Iterable[str]) -> float:
        """log P(scene) + sum log P(a plan of the scene touches class c)."""
        n = self.plans[scene]
        seen = self.with_class[scene]
        total = sum(self.plans.values())
        score = math.log(n / total)
        for c in classes:
            score += math.log((seen[c] + SMOOTHING) / (n + 2 * SMOOTHING))
        return score

    def posterior(self, classes: Iterable[str], neighbours: Sequence[SimilarPlan], top: int,
                  vote: float = 1.0) -> list[tuple[str, float]]:
        """The `top` likeliest scenes, normalised: the classes' score times (1 + vote x the similarity
        share of the neighbours set in the scene). Empty without scene data or with top <= 0."""
        if top <= 0 or not self.plans:
            return []
        wanted = sorted(set(classes))
        mass: defaultdict[str, float] = defaultdict(float)
        for plan in neighbours:
            if plan.scene is not None and plan.scene in self.plans:
                mass[plan.scene] += plan.score
        total_mass = sum(mass.values()) or 1.0
        logs = {s: self.log_likelihood(s, wanted) + math.log1p(vote * mass[s] / total_mass) for s in self.plans}
        best = max(logs.values())
        weights = {s: math.exp(v - best) for s, v in logs.items()}
        ranked = sorted(weights.items(), key=lambda kv: (-kv[1], kv[0]))[:top]
        norm = sum(w for _, w in ranked)
        return [(s, w / norm) for s, w in ranked]
