"""Grounding goals in ALFRED's terms: vocabulary mentions, task types, slots, ambiguous words."""

from __future__ import annotations

import pytest

from services.planner.alfred import grounding as g
from services.planner.alfred.grounding import GroundingPriors, PriorKey, TaskFrame, ground
from services.planner.alfred.vocabulary import Vocabulary

VOCAB = Vocabulary.default()


def test_longest_surface_wins_and_synonyms_map_to_train_names() -> None:
    names = [m.name for m in VOCAB.mentions("Put the butter knife in the refrigerator by the floor lamp")]
    assert names == ["butterknife", "fridge", "floorlamp"]


def test_plurals_and_irregular_plurals_are_mentions() -> None:
    found = VOCAB.mentions("two tomatoes and the knives")
    assert (found[0].name, found[0].plural) == ("tomato", True)
    assert found[1].surface == "knife" and found[1].plural


def test_plural_of_x_of_y_pluralises_its_head() -> None:
    found = VOCAB.mentions("two boxes of tissues, bars of soap and loaves of bread")
    assert [(m.name, m.plural) for m in found] == [("tissuebox", True), ("soapbar", True), ("bread", True)]


def test_a_receptacle_word_before_another_modifies_it() -> None:
    assert ground("Put two books in the desk drawer.", VOCAB).recep == "drawer"
    assert ground("Put two books on the desk.", VOCAB).recep == "desk"


def test_boxes_of_tissues_are_objects_not_a_movable_receptacle() -> None:
    frame = ground("Put two boxes of tissues on the table.", VOCAB)
    assert (frame.task_type, frame.obj, frame.mrecep) == (g.PICK_TWO, "tissuebox", None)


def test_ambiguous_word_lists_every_class_default_first() -> None:
    (table,) = VOCAB.mentions("the table")
    assert table.candidates[0] == "diningtable" and {"sidetable", "coffeetable"} <= set(table.candidates)


def test_from_names_keeps_only_known_classes() -> None:
    vocab = Vocabulary.from_names(["apple", "fridge"])
    assert [m.name for m in vocab.mentions("put an apple in the fridge next to the microwave")] == ["apple", "fridge"]


@pytest.mark.parametrize(("text", "frame"), [
    ("Put a heated apple in the fridge.", TaskFrame(g.HEAT, obj="apple", recep="fridge")),
    ("Place a chilled tomato on the counter.", TaskFrame(g.COOL, obj="tomato", recep="countertop")),
    ("Rinse the mug and put it in the coffee maker.", TaskFrame(g.CLEAN, obj="mug", recep="coffeemachine")),
    ("Examine the keys under the floor lamp.", TaskFrame(g.LOOK_AT, obj="keychain", toggle="floorlamp")),
    ("Put two pencils in the drawer.", TaskFrame(g.PICK_TWO, obj="pencil", recep="drawer")),
    ("Put a pen in a mug on the dresser.", TaskFrame(g.MOVABLE, obj="pen", recep="dresser", mrecep="mug")),
    ("Put a box with keys in it on a couch.", TaskFrame(g.MOVABLE, obj="keychain", recep="sofa", mrecep="box")),
    ("Put a slice of apple in the microwave.", TaskFrame(g.PICK_PLACE, obj="apple", recep="microwave", sliced=True)),
    ("Move the pillow from the sofa to the bed.", TaskFrame(g.PICK_PLACE, obj="pillow", recep="bed", source="sofa")),
    ("Throw away two pens.", TaskFrame(g.PICK_TWO, obj="pen", recep="garbagecan")),
])
def test_ground_reads_type_and_slots(text: str, frame: TaskFrame) -> None:
    assert ground(text, VOCAB) == frame


def test_appliance_named_before_the_destination_is_the_transformation() -> None:
    frame = ground("Put the egg in the fridge, then put it in the microwave.", VOCAB)
    assert (frame.task_type, frame.obj, frame.recep) == (g.COOL, "egg", "microwave")


def test_priors_resolve_an_ambiguous_word_by_role_context_and_scene() -> None:
    priors = GroundingPriors({PriorKey("T", "lamp", "book"): {"floorlamp": 3, "desklamp": 1},
                              PriorKey("", "lamp"): {"desklamp": 9}},
                             {PriorKey("T", "lamp", scene="FloorPlan5"): {"desklamp": 2}})
    assert ground("Look at the book under the lamp", VOCAB, priors).toggle == "floorlamp"
    assert ground("Look at the book under the lamp", VOCAB, priors, scene="FloorPlan5").toggle == "desklamp"
    assert ground("Look at the vase under the lamp", VOCAB, priors).toggle == "desklamp"


def test_plan_model_learns_ambiguous_words_from_train_goals(plan_model) -> None:  # type: ignore[no-untyped-def]
    # "cup" meant mug in the train plans of the fixture, and "lamp" the floor lamp.
    assert plan_model.ground("Put the cup on the desk.").obj == "mug"
    assert plan_model.ground("Look at a book under the lamp.").toggle == "floorlamp"


def test_two_words_in_a_row_for_one_class_are_one_mention() -> None:
    (roll,) = VOCAB.mentions("a toilet paper roll")
    assert (roll.name, roll.start, roll.end) == ("toiletpaper", 1, 4)
    assert ground("Place a toilet paper roll on the holder.", VOCAB).task_type == g.PICK_PLACE


def test_an_ordinal_or_another_is_not_two_objects() -> None:
    assert ground("Move a wine bottle to the second shelf.", VOCAB).task_type == g.PICK_PLACE
    assert ground("Move the watch to another table.", VOCAB).task_type == g.PICK_PLACE
    assert ground("Put both watches on the shelf.", VOCAB).task_type == g.PICK_TWO


def test_a_given_task_type_reads_the_slots_as_that_type() -> None:
    frame = ground("Put the apple in the microwave.", VOCAB, task_type=g.HEAT)
    # As a heat task the microwave is the appliance, not where the apple ends up.
    assert (frame.task_type, frame.obj, frame.recep) == (g.HEAT, "apple", None)


def test_a_destination_after_to_is_the_receptacle_not_where_the_object_lies() -> None:
    assert ground("Transfer two books on the bed to the desk.", VOCAB).recep == "desk"
    assert ground("Move the statue on the dining table to the coffee table", VOCAB).recep == "coffeetable"
    # "next to", "close to": a spatial phrase, not where the object goes; the first placement stays.
    assert ground("Put the candle on the counter next to the bathtub.", VOCAB).recep == "countertop"
    assert ground("Put the mug on the desk close to the bed.", VOCAB).recep == "desk"


def test_words_annotators_use_for_alfred_classes() -> None:
    # Mined from train-fit goals the rules read wrong (docs/experiments.md).
    assert ground("Put two spray bottles on the metal rack.", VOCAB).recep == "cart"
    assert ground("Put the chilled mug on the shelf rack", VOCAB).recep == "shelf"
    assert ground("Put toilet paper on the holder.", VOCAB).recep == "toiletpaperhanger"
    assert ground("Put two laptops on the foot rest.", VOCAB).recep == "ottoman"
    assert ground("Put the trophy on the table.", VOCAB).obj == "statue"
    assert ground("Put the empty tube in the trash.", VOCAB).obj == "toiletpaper"


def test_a_container_with_water_is_a_clean_task_whatever_else_it_says() -> None:
    assert ground("Put a bowl of water in the microwave.", VOCAB).task_type == g.CLEAN
    assert ground("Put a cold bowl of water in the freezer.", VOCAB).task_type == g.CLEAN
    assert ground("Heat a mug in the microwave.", VOCAB).task_type == g.HEAT


def test_clean_up_is_tidying_not_washing() -> None:
    assert ground("clean up forks and put them into the drawer", VOCAB).task_type == g.PICK_TWO
    assert ground("clean the fork and put it in the drawer", VOCAB).task_type == g.CLEAN


def test_a_receptacle_named_as_a_landmark_is_marked() -> None:
    assert ground("Put the plunger under the sink.", VOCAB).landmark == "under"
    assert ground("Place a clean knife in front of the microwave", VOCAB).landmark == "beside"
    assert ground("Put the plunger in the sink.", VOCAB).landmark is None
    # "from in the sink" is where the rag was, so the landmark after it is the receptacle read.
    frame = ground("To move a rag from in the sink to the right of the sink.", VOCAB)
    assert (frame.source, frame.recep, frame.landmark) == ("sinkbasin", "sinkbasin", "beside")
