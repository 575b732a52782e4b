"""The goal's similar train tasks read its arguments (`alfred/neighbours.py`, KgPolicy.frame): an
ambiguous word is the class they used, an unsaid object or receptacle theirs; only tasks of the
goal's type count, and goal_k = 0 turns it off."""

from __future__ import annotations

import pytest

from kg_schema.graph import Dataset
from services.planner.alfred.grounding import TaskFrame
from services.planner.alfred.neighbours import (
    agreed_roles,
    fill_roles,
    role_hints,
    same_type,
    unanimous_type,
    word_hints,
)
from services.planner.alfred.plan_model import AlfredPlanModel
from services.planner.policies.base import PlanContext, SimilarPlan
from services.planner.policies.kg import KgPolicy
from services.planner.schemas import PlanMode

LOOK = "look_at_obj_in_light"
HEAT = "pick_heat_then_place_in_recep"
LOOK_DESK = (("GotoLocation", ("desk",)), ("PickupObject", ("book",)), ("GotoLocation", ("desklamp",)),
             ("ToggleObject", ("desklamp",)))
HEAT_TO_SINK = (("GotoLocation", ("countertop",)), ("PickupObject", ("apple",)), ("GotoLocation", ("microwave",)),
                ("HeatObject", ("apple",)), ("GotoLocation", ("sinkbasin",)), ("PutObject", ("apple", "sinkbasin")))
PLACE = "pick_and_place_simple"
PLACE_MUG_DESK = (("GotoLocation", ("cabinet",)), ("PickupObject", ("mug",)), ("GotoLocation", ("desk",)),
                  ("PutObject", ("mug", "desk")))
HEAT_MUG = tuple((a, tuple("mug" if x == "apple" else x for x in args)) for a, args in HEAT_TO_SINK)


def _ctx(task: str, similar: tuple[SimilarPlan, ...], scene: str | None = None) -> PlanContext:
    return PlanContext(task=task, caption=None, history=(), dataset=Dataset.ALFRED, mode=PlanMode.PLAN_S,
                       similar=similar, scene=scene)


def test_hints_are_the_similarity_mass_of_each_class_once_per_task() -> None:
    similar = [SimilarPlan("a", 0.9, LOOK, LOOK_DESK), SimilarPlan("b", 0.5, HEAT, HEAT_TO_SINK)]
    hints = word_hints(similar)
    assert hints["desklamp"] == pytest.approx(0.9)  # twice in its plan, counted once
    assert hints["apple"] == pytest.approx(0.5) and "floorlamp" not in hints
    assert same_type(similar, HEAT, 5) == similar[1:] and same_type(similar, LOOK, 0) == []


def test_an_unsaid_receptacle_comes_from_the_neighbours_with_the_same_object() -> None:
    similar = [SimilarPlan("mug", 0.95, HEAT, HEAT_MUG), SimilarPlan("apple", 0.6, HEAT, HEAT_TO_SINK)]
    frame = TaskFrame(HEAT, obj="apple")
    assert fill_roles(frame, similar) == TaskFrame(HEAT, obj="apple", recep="sinkbasin")
    said = TaskFrame(HEAT, obj="apple", recep="fridge")
    assert fill_roles(said, similar) is said  # what the goal says is kept
    assert fill_roles(TaskFrame(HEAT), similar) == TaskFrame(HEAT, obj="mug", recep="sinkbasin")


def test_the_policy_reads_an_ambiguous_word_as_its_neighbours_did(plan_model: AlfredPlanModel) -> None:
    goal = "Put a mug on the table."  # "table": diningtable, desk or countertop in the model's vocabulary
    alone = KgPolicy(plan_model).frame(_ctx(goal, ()), plan_model)
    assert alone.recep == "diningtable"
    desk = (SimilarPlan("Put a mug on the desk.", 0.9, PLACE, PLACE_MUG_DESK),)
    assert KgPolicy(plan_model, goal_k=5, similar_parts=HINTS).frame(_ctx(goal, desk), plan_model).recep == "desk"
    assert KgPolicy(plan_model, goal_k=0).frame(_ctx(goal, desk), plan_model) == alone
    # The default reading takes no word hints from the neighbours (they do not carry over to unseen floor plans).
    assert KgPolicy(plan_model, goal_k=5).frame(_ctx(goal, desk), plan_model) == alone
    other_type = (SimilarPlan("Put a heated mug on the desk.", 0.9, HEAT, PLACE_MUG_DESK),)
    assert KgPolicy(plan_model, goal_k=5).frame(_ctx(goal, other_type), plan_model) == alone


def test_with_the_scene_known_only_its_tasks_read_the_goal(plan_model: AlfredPlanModel) -> None:
    goal = "Put a mug on the table."
    desk = (SimilarPlan("Put a mug on the desk.", 0.9, PLACE, PLACE_MUG_DESK, "FloorPlan301"),)
    policy = KgPolicy(plan_model, goal_k=5, similar_parts=HINTS)
    assert policy.frame(_ctx(goal, desk, scene="FloorPlan301"), plan_model).recep == "desk"
    elsewhere = policy.frame(_ctx(goal, desk, scene="FloorPlan1"), plan_model)
    assert elsewhere == KgPolicy(plan_model, goal_k=0).frame(_ctx(goal, (), scene="FloorPlan1"), plan_model)


HINTS = ("type", "hints", "fill", "agree")  # every part of the neighbours' reading
HEAT_CUP = tuple((a, tuple("cup" if x == "apple" else x for x in args)) for a, args in HEAT_TO_SINK)
SLICE = (("GotoLocation", ("countertop",)), ("PickupObject", ("knife",)), ("GotoLocation", ("apple",)),
         ("SliceObject", ("apple",)), ("PutObject", ("knife", "countertop")), ("PickupObject", ("apple",)),
         ("GotoLocation", ("microwave",)), ("HeatObject", ("apple",)), ("GotoLocation", ("sinkbasin",)),
         ("PutObject", ("apple", "sinkbasin")))


def test_a_named_role_none_of_the_neighbours_used_yields_to_their_similarity_majority() -> None:
    frame = TaskFrame(HEAT, obj="cup", recep="sinkbasin")
    mugs = [SimilarPlan(f"m{i}", 0.8, HEAT, HEAT_MUG) for i in range(3)]
    others = [SimilarPlan("a", 0.9, HEAT, HEAT_TO_SINK), SimilarPlan("b", 0.7, HEAT, HEAT_TO_SINK)]
    assert agreed_roles(frame, [*mugs, *others]).obj == "mug"    # 2.4 of 4.0
    # Weighted, not counted: two close apples outweigh three distant mugs (1.6 of 2.5).
    far = [SimilarPlan(f"f{i}", 0.3, HEAT, HEAT_MUG) for i in range(3)]
    assert agreed_roles(frame, [*far, *others]).obj == "apple"
    # No value with half the mass: the goal's own word stays.
    potato = tuple((a, tuple("potato" if x == "apple" else x for x in args)) for a, args in HEAT_TO_SINK)
    three_ways = [mugs[0], others[0], SimilarPlan("p", 0.7, HEAT, potato)]
    assert agreed_roles(frame, three_ways).obj == "cup"    # the apple's 0.9 of 2.4
    # One neighbour that used the goal's own class keeps it, however many used another.
    cup = SimilarPlan("c", 0.1, HEAT, HEAT_CUP)
    assert agreed_roles(frame, [*mugs, cup]).obj == "cup"
    # The receptacle all of them used stays; an unnamed role is fill_roles' business.
    assert agreed_roles(frame, mugs).recep == "sinkbasin"
    assert agreed_roles(TaskFrame(HEAT, obj=None), mugs).obj is None


def test_role_hints_are_the_similarity_mass_per_role() -> None:
    similar = [SimilarPlan("a", 0.9, HEAT, HEAT_TO_SINK), SimilarPlan("b", 0.5, PLACE, PLACE_MUG_DESK)]
    hints = role_hints(similar)
    assert hints["O"] == pytest.approx({"apple": 0.9, "mug": 0.5})
    assert hints["R"] == pytest.approx({"sinkbasin": 0.9, "desk": 0.5})
    assert hints["S"] == pytest.approx({"countertop": 0.9, "cabinet": 0.5})  # where the object was fetched


def test_a_word_is_read_by_the_class_its_role_had_in_the_neighbours(plan_model: AlfredPlanModel) -> None:
    # "table" as the receptacle: the neighbours fetched from the dining table but put on the desk.
    fetched_at_table = (("GotoLocation", ("diningtable",)), ("PickupObject", ("mug",)), ("GotoLocation", ("desk",)),
                        ("PutObject", ("mug", "desk")))
    similar = (SimilarPlan("Put a mug on the table.", 0.9, PLACE, fetched_at_table),)
    assert word_hints(similar)["diningtable"] == word_hints(similar)["desk"]  # any role: a tie
    frame = KgPolicy(plan_model, goal_k=5, similar_parts=HINTS).frame(_ctx("Put a mug on the table.", similar),
                                                                       plan_model)
    assert frame.recep == "desk"


def test_unanimous_neighbours_overrule_the_task_type_the_words_say(plan_model: AlfredPlanModel) -> None:
    goal = "Put a mug on the desk."  # the words say pick and place
    heated = tuple(SimilarPlan(f"h{i}", 0.9, HEAT, HEAT_MUG) for i in range(5))
    assert unanimous_type(heated, 5) == HEAT and unanimous_type(heated[:4], 5) is None
    frame = KgPolicy(plan_model, goal_k=5).frame(_ctx(goal, heated), plan_model)
    assert (frame.task_type, frame.obj) == (HEAT, "mug")
    split = (*heated[:4], SimilarPlan("p", 0.5, PLACE, PLACE_MUG_DESK))
    assert unanimous_type(split, 5) is None
    assert KgPolicy(plan_model, goal_k=5).frame(_ctx(goal, split), plan_model).task_type == PLACE
    assert KgPolicy(plan_model, goal_k=0).frame(_ctx(goal, heated), plan_model).task_type == PLACE


def test_a_sliced_goal_takes_the_knife_its_neighbours_used() -> None:
    butter = tuple((a, tuple("butterknife" if x == "knife" else x for x in args)) for a, args in SLICE)
    similar = [SimilarPlan("a", 0.9, HEAT, butter), SimilarPlan("b", 0.5, HEAT, SLICE),
               SimilarPlan("c", 0.3, HEAT, SLICE)]
    sliced = TaskFrame(HEAT, obj="apple", recep="sinkbasin", sliced=True)
    assert fill_roles(sliced, similar).knife == "butterknife"  # 0.9 against 0.8
    assert fill_roles(TaskFrame(HEAT, obj="apple", recep="sinkbasin"), similar).knife is None  # not sliced
    model = AlfredPlanModel.build([])
    assert model.roles_for(fill_roles(sliced, similar)).knife == "butterknife"


def test_a_task_type_the_words_name_is_not_overruled(plan_model: AlfredPlanModel) -> None:
    looked = tuple(SimilarPlan(f"l{i}", 0.9, LOOK, LOOK_DESK) for i in range(5))
    frame = KgPolicy(plan_model, goal_k=5).frame(_ctx("Put a heated apple in the fridge.", looked), plan_model)
    assert frame.task_type == HEAT
