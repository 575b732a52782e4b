"""The modes every layer names: how the planner uses the graph, which policy plans, and the
navigation agent's modes (the planner's three, or none: `base`)."""

from __future__ import annotations

from enum import StrEnum


class PlanMode(StrEnum):
    PLAN_D = "planD"  # no graph
    PLAN_S = "planS"  # the task's own dataset's graph
    PLAN_F = "planF"  # every dataset's graph (fused)


class PolicyName(StrEnum):
    KG = "kg"
    LLM = "llm"


class NavMode(StrEnum):
    BASE = "base"     # no planner: the whole instruction is the one subtask
    PLAN_D = PlanMode.PLAN_D.value
    PLAN_S = PlanMode.PLAN_S.value
    PLAN_F = PlanMode.PLAN_F.value


def values(enum: type[StrEnum]) -> list[str]:
    """The values of an enum, for argparse choices and messages."""
    return [m.value for m in enum]


class NavDataset(StrEnum):
    """The datasets whose episodes run on the Matterport3D navigation graphs."""

    R2R = "r2r"
    REVERIE = "reverie"


class InstructionKind(StrEnum):
    """What a navigation agent is told: the dataset's instruction, or only its goal part (R2R)."""

    FULL = "full"
    COARSE = "coarse"
