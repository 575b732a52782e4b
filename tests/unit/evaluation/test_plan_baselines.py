"""The evaluation's reference points: gold frames and the oracle most-common-plan baseline."""

from __future__ import annotations

import asyncio

from evaluation.plan_baselines import OracleModePlan, gold_frame
from kg_schema.graph import Dataset
from kg_schema.records import Subtask
from services.planner.alfred import grounding as g
from services.planner.policies.base import PlanContext
from services.planner.schemas import PlanMode
from tests.unit.planner.conftest import HEAT_APPLE, HEAT_POTATO


def test_gold_frame_reads_pddl_params() -> None:
    traj = {"task_type": g.LOOK_AT, "pddl_params": {"object_target": "AlarmClock", "parent_target": "",
                                                    "mrecep_target": "", "toggle_target": "DeskLamp",
                                                    "object_sliced": False}}
    assert gold_frame(traj) == g.TaskFrame(g.LOOK_AT, obj="alarmclock", toggle="desklamp")


def test_oracle_mode_plan_copies_the_most_common_plan_of_the_params() -> None:
    frame = g.TaskFrame(g.HEAT, obj="apple", recep="fridge")
    baseline = OracleModePlan([(frame, HEAT_APPLE), (frame, HEAT_APPLE), (frame, HEAT_POTATO)], {"heat it": frame})

    def step(history: tuple[Subtask, ...]) -> Subtask | None:
        ctx = PlanContext("heat it", None, history, Dataset.ALFRED, PlanMode.PLAN_S)
        return asyncio.run(baseline.decide(ctx, [])).step

    history: tuple[Subtask, ...] = ()
    while (s := step(history)) is not None:
        history += (s,)
    assert [h.subgoal for h in history] == list(HEAT_APPLE)
    assert step(()) is not None and asyncio.run(baseline.decide(
        PlanContext("unknown goal", None, (), Dataset.ALFRED, PlanMode.PLAN_S), [])).done
