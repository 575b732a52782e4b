"""The plan model: roles, the concept chain, the location prior, and when a plan ends."""

from __future__ import annotations

from services.planner.alfred import grounding as g
from services.planner.alfred.grounding import TaskFrame
from services.planner.alfred.plan_model import AlfredPlanModel
from services.planner.alfred.roles import Roles, abstract_plan, instantiate, roles_of_plan
from tests.unit.planner.conftest import HEAT_APPLE


def test_roles_of_a_plan_come_from_the_plan_itself() -> None:
    roles = roles_of_plan(g.HEAT, HEAT_APPLE)
    assert roles == Roles(obj="apple", recep="fridge")
    assert abstract_plan(HEAT_APPLE, roles) == (
        "GotoLocation ?", "PickupObject O", "GotoLocation ?", "HeatObject O", "GotoLocation ?", "PutObject O R")


def test_sliced_plans_have_a_knife_role() -> None:
    plan = (("GotoLocation", ("countertop",)), ("PickupObject", ("knife",)), ("SliceObject", ("bread",)),
            ("PutObject", ("knife", "countertop")), ("PickupObject", ("bread",)), ("PutObject", ("bread", "fridge")))
    roles = roles_of_plan(g.PICK_PLACE, plan)
    assert (roles.obj, roles.knife, roles.recep) == ("bread", "knife", "fridge")


def test_instantiate_needs_every_role() -> None:
    assert instantiate("PutObject O R", Roles(obj="egg", recep="sinkbasin")) == ("PutObject", ("egg", "sinkbasin"))
    assert instantiate("PutObject O R", Roles(obj="egg")) is None
    assert instantiate("GotoLocation ?", Roles(obj="egg")) is None


def _rollout(model: AlfredPlanModel, frame: TaskFrame, scene: str | None = None) -> list:
    history: list = []
    for _ in range(20):
        best = model.propose(frame, history, scene)[0]
        if best.subgoal is None:
            return history
        history.append(best.subgoal)
    raise AssertionError("the plan never ended")


def test_composes_a_heat_plan_for_an_object_never_heated_in_train(plan_model: AlfredPlanModel) -> None:
    frame = TaskFrame(g.HEAT, obj="mug", recep="desk")
    plan = _rollout(plan_model, frame)
    assert [a for a, _ in plan] == ["GotoLocation", "PickupObject", "GotoLocation", "HeatObject", "GotoLocation",
                                    "PutObject"]
    assert plan[1] == ("PickupObject", ("mug",)) and plan[3] == ("HeatObject", ("mug",))
    assert plan[2] == ("GotoLocation", ("microwave",))   # before heating: always the microwave
    assert plan[-1] == ("PutObject", ("mug", "desk"))


def test_location_prior_follows_the_object_and_the_scene(plan_model: AlfredPlanModel) -> None:
    frame = TaskFrame(g.HEAT, obj="apple", recep="fridge")
    first = plan_model.propose(frame, [])[0]
    assert first.subgoal == ("GotoLocation", ("countertop",))  # where apples were found before a pickup
    potato = plan_model.propose(TaskFrame(g.HEAT, obj="potato", recep="sinkbasin"), [])[0]
    assert potato.subgoal == ("GotoLocation", ("diningtable",))
    assert _rollout(plan_model, frame) == list(HEAT_APPLE)


def test_the_end_token_says_done(plan_model: AlfredPlanModel) -> None:
    frame = TaskFrame(g.HEAT, obj="apple", recep="fridge")
    (end, *_) = plan_model.propose(frame, list(HEAT_APPLE))
    assert end.subgoal is None and end.probability == 1.0


def test_history_overrides_a_misread_object(plan_model: AlfredPlanModel) -> None:
    frame = TaskFrame(g.HEAT, obj="tomato", recep="fridge")  # the goal was misread
    history = list(HEAT_APPLE[:2])                               # but the agent picked up the apple
    assert plan_model.propose(frame, history)[0].subgoal == ("GotoLocation", ("microwave",))
    assert plan_model.propose(frame, [*history, HEAT_APPLE[2]])[0].subgoal == ("HeatObject", ("apple",))


def test_a_named_source_is_where_the_object_is_fetched(plan_model: AlfredPlanModel) -> None:
    plan_model.source_hits.update({True: 7, False: 3})  # the train hit rate of named sources: 0.7
    try:
        frame = TaskFrame(g.HEAT, obj="apple", recep="fridge", source="diningtable")
        first = plan_model.propose(frame, [])
        assert first[0].subgoal == ("GotoLocation", ("diningtable",)) and abs(first[0].probability - 0.7) < 1e-9
        # Only the first fetch: after the pickup, navigation follows the prior again.
        later = plan_model.propose(frame, list(HEAT_APPLE[:2]))[0]
        assert later.subgoal == ("GotoLocation", ("microwave",))
    finally:
        plan_model.source_hits.clear()
