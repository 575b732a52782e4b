"""The plan model: roles, the concept chain, the location prior, and when a plan ends."""

from __future__ import annotations

from services.planner.alfred import grounding as g
from services.planner.alfred.grounding import TaskFrame
from services.planner.alfred.plan_model import AlfredPlanModel, PlanExample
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


def _two_books(first: str, second: str) -> tuple:
    return (("GotoLocation", (first,)), ("PickupObject", ("book",)), ("GotoLocation", ("sofa",)),
            ("PutObject", ("book", "sofa")), ("GotoLocation", (second,)), ("PickupObject", ("book",)),
            ("GotoLocation", ("sofa",)), ("PutObject", ("book", "sofa")))


def _two_books_model() -> AlfredPlanModel:
    # Where train books lay before a pickup: mostly on the dresser, once on the coffee table.
    examples = [PlanExample("Put two books on the sofa.", g.PICK_TWO, _two_books("dresser", "dresser"))] * 3
    examples.append(PlanExample("Put two books on the sofa.", g.PICK_TWO, _two_books("coffeetable", "dresser")))
    model = AlfredPlanModel.build(examples)
    model.source_hits.update({True: 7, False: 3})  # the train hit rate of named sources: 0.7
    return model


def _rollout_with(model: AlfredPlanModel, frame: TaskFrame, every_fetch: bool) -> list:
    history: list = []
    for _ in range(20):
        best = model.propose(frame, history, source_every_fetch=every_fetch)[0]
        if best.subgoal is None:
            return history
        history.append(best.subgoal)
    raise AssertionError("the plan never ended")


def test_a_named_source_for_every_fetch_sends_the_second_object_there_too() -> None:
    model = _two_books_model()
    # "Retrieve two books from the coffee table, put them on the sofa."
    frame = TaskFrame(g.PICK_TWO, obj="book", recep="sofa", source="coffeetable")
    default = _rollout_with(model, frame, every_fetch=False)
    assert default[0] == ("GotoLocation", ("coffeetable",))  # the first fetch: the named source
    assert default[4] == ("GotoLocation", ("dresser",))      # the second: the prior (the default)
    every = _rollout_with(model, frame, every_fetch=True)
    assert every == list(_two_books("coffeetable", "coffeetable"))
    second = model.propose(frame, every[:4], source_every_fetch=True)[0]
    # r [loc = source] + (1 - r) P_prior: 0.7 + 0.3 * 1/8 (the prior's one coffee-table fetch of eight)
    assert second.subgoal == ("GotoLocation", ("coffeetable",)) and abs(second.probability - 0.7375) < 1e-9


def test_a_goal_naming_no_source_plans_the_same_with_every_fetch() -> None:
    model = _two_books_model()
    frame = TaskFrame(g.PICK_TWO, obj="book", recep="sofa")
    plan = _rollout_with(model, frame, every_fetch=True)
    assert plan == _rollout_with(model, frame, every_fetch=False) == list(_two_books("dresser", "dresser"))


SLICE_BREAD = (("GotoLocation", ("countertop",)), ("PickupObject", ("knife",)), ("GotoLocation", ("bread",)),
               ("SliceObject", ("bread",)), ("GotoLocation", ("countertop",)), ("PutObject", ("knife", "countertop")),
               ("GotoLocation", ("countertop",)), ("PickupObject", ("bread",)), ("GotoLocation", ("fridge",)),
               ("PutObject", ("bread", "fridge")))


def test_the_knife_in_hand_before_slicing_is_the_knife_not_the_object() -> None:
    model = AlfredPlanModel.build([PlanExample("Put a slice of bread in the fridge.", g.PICK_PLACE, SLICE_BREAD)])
    frame = TaskFrame(g.PICK_PLACE, obj="bread", recep="fridge", sliced=True)
    roles = model.roles_for(frame, SLICE_BREAD[:2])
    assert (roles.obj, roles.knife) == ("bread", "knife")
    # So the next steps are the slicing, not a plan for the knife.
    assert model.propose(frame, list(SLICE_BREAD[:2]))[0].subgoal == ("GotoLocation", ("bread",))
    assert _rollout(model, frame) == list(SLICE_BREAD)


def test_tokens_naming_the_same_subgoal_pool_their_probability() -> None:
    # After slicing, the knife went to the final receptacle (token "PutObject K R") once and to the
    # countertop by name twice; with the fridge as R, "PutObject K fridge" is one more way to say R.
    to_recep = (*SLICE_BREAD[:4], ("GotoLocation", ("fridge",)), ("PutObject", ("knife", "fridge")), *SLICE_BREAD[6:])
    to_fridge_by_name = tuple(s if s != ("PutObject", ("bread", "fridge")) else ("PutObject", ("bread", "cabinet"))
                              for s in to_recep)
    examples = [PlanExample("a", g.PICK_PLACE, SLICE_BREAD), PlanExample("b", g.PICK_PLACE, SLICE_BREAD),
                PlanExample("c", g.PICK_PLACE, to_recep), PlanExample("d", g.PICK_PLACE, to_fridge_by_name),
                PlanExample("e", g.PICK_PLACE, to_fridge_by_name)]
    model = AlfredPlanModel.build(examples)
    frame = TaskFrame(g.PICK_PLACE, obj="bread", recep="fridge", sliced=True)
    history = [*SLICE_BREAD[:4], ("GotoLocation", ("fridge",))]
    proposals = model.propose(frame, history)
    subgoals = [p.subgoal for p in proposals]
    assert len(subgoals) == len(set(subgoals))  # one proposal per subgoal
    # "PutObject K R" (1 of 5) and "PutObject K fridge" (2 of 5) are the same subgoal here: 3 of 5.
    assert proposals[0].subgoal == ("PutObject", ("knife", "fridge"))
    assert abs(proposals[0].probability - 0.6) < 1e-9



def test_an_ambiguous_source_word_means_where_train_goals_fetched_from() -> None:
    def fetched_at(place: str) -> PlanExample:
        return PlanExample("Move the keys from the table to the sofa.", g.PICK_PLACE, (
            ("GotoLocation", (place,)), ("PickupObject", ("keychain",)), ("GotoLocation", ("sofa",)),
            ("PutObject", ("keychain", "sofa"))))
    # "table" as the final receptacle means the dining table: the source role keeps its own counts.
    put_on_table = PlanExample("Put the keys on the table.", g.PICK_PLACE, (
        ("GotoLocation", ("sofa",)), ("PickupObject", ("keychain",)), ("GotoLocation", ("diningtable",)),
        ("PutObject", ("keychain", "diningtable"))))
    model = AlfredPlanModel.build([fetched_at("sidetable"), fetched_at("sidetable"), fetched_at("diningtable"),
                                   put_on_table, put_on_table, put_on_table])
    assert model.ground("Move the keys from the table to the bed.").source == "sidetable"
    assert model.ground("Put the keys on the table.").recep == "diningtable"


def _put(obj: str, recep: str) -> tuple:
    # Fetched from the sink, so the vocabulary (the train args) knows the word.
    return (("GotoLocation", ("sinkbasin",)), ("PickupObject", (obj,)), ("GotoLocation", (recep,)),
            ("PutObject", (obj, recep)))


def test_a_landmark_receptacle_gives_way_to_where_train_goals_put_the_object() -> None:
    under = [PlanExample("Put the mug under the sink.", g.PICK_PLACE, _put("mug", "cabinet"))] * 4
    below = PlanExample("Put a cup below the sink.", g.PICK_PLACE, _put("cup", "drawer"))
    model = AlfredPlanModel.build([*under, below])
    # Five train goals named the sink as a landmark ("under" it), four of them put the object in a cabinet.
    assert model.landmarks[("under", "sinkbasin")] == {"cabinet": 4, "drawer": 1}
    assert model.ground("Put the plunger under the sink.").recep == "cabinet"
    assert model.ground("Put the plunger in the sink.").recep == "sinkbasin"
    # Fewer than LANDMARK_MIN such goals: the landmark stays the receptacle.
    few = AlfredPlanModel.build(under)
    assert few.ground("Put the plunger under the sink.").recep == "sinkbasin"
