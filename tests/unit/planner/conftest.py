"""Fixtures of the planner unit tests: a small plan model from hand-written train plans."""

from __future__ import annotations

import pytest

from services.planner.alfred.plan_model import AlfredPlanModel, PlanExample

HEAT_APPLE = (("GotoLocation", ("countertop",)), ("PickupObject", ("apple",)), ("GotoLocation", ("microwave",)),
              ("HeatObject", ("apple",)), ("GotoLocation", ("fridge",)), ("PutObject", ("apple", "fridge")))
HEAT_POTATO = (("GotoLocation", ("diningtable",)), ("PickupObject", ("potato",)),
               ("GotoLocation", ("microwave",)), ("HeatObject", ("potato",)), ("GotoLocation", ("sinkbasin",)),
               ("PutObject", ("potato", "sinkbasin")))
PLACE_MUG = (("GotoLocation", ("cabinet",)), ("PickupObject", ("mug",)), ("GotoLocation", ("desk",)),
             ("PutObject", ("mug", "desk")))
LOOK_BOOK = (("GotoLocation", ("bed",)), ("PickupObject", ("book",)), ("GotoLocation", ("floorlamp",)),
             ("ToggleObject", ("floorlamp",)))

EXAMPLES = [
    PlanExample("Put a heated apple in the fridge.", "pick_heat_then_place_in_recep", HEAT_APPLE, "FloorPlan1"),
    PlanExample("Put a warm apple in the refrigerator.", "pick_heat_then_place_in_recep", HEAT_APPLE, "FloorPlan1"),
    PlanExample("Place a hot potato in the sink.", "pick_heat_then_place_in_recep", HEAT_POTATO, "FloorPlan2"),
    PlanExample("Put a mug on the desk.", "pick_and_place_simple", PLACE_MUG, "FloorPlan301"),
    PlanExample("Put the cup on the desk.", "pick_and_place_simple", PLACE_MUG, "FloorPlan301"),
    PlanExample("Look at a book under the lamp.", "look_at_obj_in_light", LOOK_BOOK, "FloorPlan302"),
]


@pytest.fixture(scope="session")
def plan_model() -> AlfredPlanModel:
    return AlfredPlanModel.build(EXAMPLES)
