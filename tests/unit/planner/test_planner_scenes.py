"""The scene guess of a goal-only planner: the goal's classes and the similar tasks' scenes, and the
location prior mixed over the guessed scenes."""

from __future__ import annotations

import pytest

from kg_schema.graph import Dataset
from services.planner.alfred import grounding as g
from services.planner.alfred.grounding import TaskFrame
from services.planner.alfred.plan_model import AlfredPlanModel, PlanExample
from services.planner.alfred.scenes import ScenePrior
from services.planner.policies.base import PlanContext, SimilarPlan
from services.planner.policies.kg import KgPolicy
from services.planner.schemas import PlanMode
from tests.unit.planner.conftest import EXAMPLES, HEAT_APPLE, HEAT_POTATO

HEAT = "pick_heat_then_place_in_recep"
# The same kind of goal in two kitchens: the apple lies on the countertop in one, on the table in the other.
APPLE_ON_TABLE = (("GotoLocation", ("diningtable",)), *HEAT_APPLE[1:])
KITCHENS = [
    *(PlanExample("Put a heated apple in the fridge.", HEAT, HEAT_APPLE, "FloorPlan1") for _ in range(3)),
    *(PlanExample("Put a heated apple in the fridge.", HEAT, APPLE_ON_TABLE, "FloorPlan2") for _ in range(2)),
    PlanExample("Place a hot potato in the sink.", HEAT, HEAT_POTATO, "FloorPlan2"),
]


def _neighbour(scene: str, score: float = 0.9) -> SimilarPlan:
    return SimilarPlan("Put a heated apple in the fridge.", score, HEAT, HEAT_APPLE, scene)


def test_a_scene_whose_plans_never_touch_the_goals_classes_is_unlikely() -> None:
    prior = ScenePrior()
    for ex in EXAMPLES:
        prior.add(ex.scene, ex.plan)
    ranked = prior.posterior(["mug", "desk"], [], top=4)
    assert ranked[0][0] == "FloorPlan301" and ranked[0][1] > 0.8
    assert sum(p for _, p in ranked) == pytest.approx(1.0)
    assert len(prior.posterior(["apple"], [], top=2)) == 2 and prior.posterior(["apple"], [], top=0) == []
    assert ScenePrior().posterior(["apple"], [], top=3) == []  # no scene data, no guess


def test_the_similar_tasks_scenes_vote() -> None:
    prior = ScenePrior()
    for ex in KITCHENS:
        prior.add(ex.scene, ex.plan)
    by_classes = dict(prior.posterior(["apple", "fridge", "microwave"], [], top=2))
    voted = dict(prior.posterior(["apple", "fridge", "microwave"], [_neighbour("FloorPlan2")], top=2, vote=5.0))
    assert by_classes["FloorPlan1"] > by_classes["FloorPlan2"]
    assert voted["FloorPlan2"] > voted["FloorPlan1"]
    unvoted = dict(prior.posterior(["apple", "fridge", "microwave"], [_neighbour("FloorPlan2")], top=2, vote=0.0))
    assert unvoted == pytest.approx(by_classes)


def test_the_first_target_is_mixed_over_the_guessed_scenes() -> None:
    model = AlfredPlanModel.build(KITCHENS)
    frame = TaskFrame(task_type=g.HEAT, obj="apple", recep="fridge")

    def first(scenes: list[tuple[str, float]]) -> tuple:
        return model.propose(frame, [], None, scenes=scenes)[0].subgoal

    assert first([]) == ("GotoLocation", ("countertop",))  # pooled: 3 trials on the countertop, 2 on the table
    assert first([("FloorPlan2", 0.8), ("FloorPlan1", 0.2)]) == ("GotoLocation", ("diningtable",))
    assert first([("FloorPlan1", 1.0)]) == ("GotoLocation", ("countertop",))
    # a given scene wins over any guess
    assert model.propose(frame, [], "FloorPlan1", scenes=[("FloorPlan2", 1.0)])[0].subgoal == \
        ("GotoLocation", ("countertop",))


def test_the_kg_policy_guesses_only_without_a_scene_and_reads_neighbours_only_with_goal_k() -> None:
    model = AlfredPlanModel.build(KITCHENS)
    ctx = PlanContext(task="Put a heated apple in the fridge.", caption=None, history=(), dataset=Dataset.ALFRED,
                      mode=PlanMode.PLAN_S, similar=(_neighbour("FloorPlan2"),))
    frame = model.ground(ctx.task)
    assert KgPolicy(model, scene_k=0).scenes(ctx, model, frame) == []
    with_votes = dict(KgPolicy(model, scene_k=2, scene_vote=5.0, goal_k=5).scenes(ctx, model, frame))
    without = dict(KgPolicy(model, scene_k=2, scene_vote=5.0, goal_k=0).scenes(ctx, model, frame))
    assert with_votes["FloorPlan2"] > without["FloorPlan2"]
    given = PlanContext(**{**ctx.__dict__, "scene": "FloorPlan1"})
    assert KgPolicy(model, scene_k=2).scenes(given, model, frame) == []
