"""Where a goal-only plan first leaves the gold one, and the breakdown over a plans file."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from evaluation.plan_errors import (
    FIRST_LOCATION,
    LATER_LOCATION,
    SHAPE,
    breakdown,
    classify,
    episode_row,
    first_divergence,
    format_breakdown,
    only_first_location,
    won_lost,
)
from kg_schema.paths import PROJECT_ROOT

GOLD = [("gotolocation", ("countertop",)), ("pickupobject", ("apple",)), ("gotolocation", ("fridge",)),
        ("putobject", ("apple", "fridge"))]
FRAME = {"task_type": "pick_and_place_simple", "obj": "apple", "recep": "fridge", "mrecep": None, "toggle": None,
         "sliced": False, "source": None}


def _with(i: int, step: tuple[str, tuple[str, ...]]) -> list:
    return [step if j == i else s for j, s in enumerate(GOLD)]


def test_an_exact_plan_has_no_divergence() -> None:
    assert first_divergence(GOLD, GOLD) is None and classify(GOLD, GOLD, FRAME) is None
    assert not only_first_location(GOLD, GOLD)


def test_the_first_navigation_target_alone() -> None:
    wrong = _with(0, ("gotolocation", ("diningtable",)))
    assert classify(wrong, GOLD, FRAME) == (0, FIRST_LOCATION)
    assert only_first_location(wrong, GOLD)
    also_later = [*wrong[:3], ("putobject", ("apple", "cabinet"))]
    assert classify(also_later, GOLD, FRAME) == (0, FIRST_LOCATION) and not only_first_location(also_later, GOLD)


def test_a_later_target_an_argument_by_its_gold_role_and_the_shape() -> None:
    assert classify(_with(2, ("gotolocation", ("cabinet",))), GOLD, FRAME) == (2, LATER_LOCATION)
    assert classify(_with(1, ("pickupobject", ("tomato",))), GOLD, FRAME) == (1, "object")
    assert classify(_with(3, ("putobject", ("apple", "cabinet"))), GOLD, FRAME) == (3, "receptacle")
    knife = [("pickupobject", ("butterknife",))]
    assert classify(knife, [("pickupobject", ("knife",))], FRAME) == (0, "knife")
    assert classify(_with(1, ("heatobject", ("apple",))), GOLD, FRAME) == (1, SHAPE)
    assert classify(GOLD[:3], GOLD, FRAME) == (3, SHAPE)          # stopped early
    assert classify([*GOLD, GOLD[0]], GOLD, FRAME) == (4, SHAPE)  # went on


def test_breakdown_counts_by_task_type_and_step(tmp_path: Path) -> None:
    rows = [episode_row("a", "put an apple in the fridge", "pick_and_place_simple", "FloorPlan1", GOLD, GOLD,
                        FRAME, FRAME),
            episode_row("b", "put an apple in the fridge", "pick_and_place_simple", "FloorPlan1", GOLD,
                        _with(0, ("gotolocation", ("diningtable",))), FRAME, FRAME),
            episode_row("c", "heat it", "pick_heat_then_place_in_recep", None, GOLD,
                        _with(1, ("pickupobject", ("tomato",))), {**FRAME, "obj": "tomato"}, FRAME)]
    result = breakdown(json.loads(json.dumps(rows)))  # as read back from the file
    assert result["totals"] == {"episodes": 3, "exact": 1, "failed": 2, FIRST_LOCATION: 1, "only first location": 1,
                                "frame wrong": 1, "object": 1}
    assert result["by_task_type"]["pick_and_place_simple"]["exact"] == 1
    assert result["by_step"] == {"0": {FIRST_LOCATION: 1}, "1": {"object": 1}}
    table = format_breakdown(result)
    assert "| **all** | 3 | 1 | 2 | 1 | 1 | 1 | 1 |" in table

    path = tmp_path / "plans.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    script = PROJECT_ROOT / "scripts" / "plan_errors.py"
    out = subprocess.run([sys.executable, str(script), str(path)], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == table
    path.write_text('{"uid": "x"}\n')
    bad = subprocess.run([sys.executable, str(script), str(path)], capture_output=True, text=True)
    assert bad.returncode != 0 and "line 1 is not a plans record" in bad.stderr and "Traceback" not in bad.stderr


def test_won_and_lost_plans_against_a_base(tmp_path: Path) -> None:
    wrong = _with(0, ("gotolocation", ("diningtable",)))
    def rows(*plans: list) -> list[dict]:
        written = [episode_row(uid, "put an apple in the fridge", "pick_and_place_simple", None, GOLD, plan, FRAME,
                               FRAME) for uid, plan in zip("abc"[:len(plans)], plans, strict=True)]
        return json.loads(json.dumps(written))
    base, new = rows(GOLD, wrong, wrong), rows(wrong, GOLD, GOLD)
    diff = won_lost(base, new)
    assert (diff["exact_base"], diff["exact"], diff["won"], diff["lost"]) == (1, 2, 2, 1)
    assert diff["won_uids"] == ["b", "c"] and diff["lost_uids"] == ["a"]
    assert won_lost(base, base)["won"] == won_lost(base, base)["lost"] == 0
    with pytest.raises(ValueError, match="episodes"):
        won_lost(base, rows(GOLD, GOLD))
    with pytest.raises(ValueError, match="episode 1 differs"):
        won_lost(base, [{**new[0], "uid": "z"}, *new[1:]])

    script = PROJECT_ROOT / "scripts" / "plan_errors.py"
    (tmp_path / "base.jsonl").write_text("".join(json.dumps(r) + "\n" for r in base))
    (tmp_path / "new.jsonl").write_text("".join(json.dumps(r) + "\n" for r in new))
    out = subprocess.run([sys.executable, str(script), str(tmp_path / "new.jsonl"), "--against",
                          str(tmp_path / "base.jsonl")], capture_output=True, text=True, check=True)
    assert out.stdout.splitlines() == ["exact 1 -> 2 of 3: won 2, lost 1", "won: b c", "lost: a"]
    (tmp_path / "short.jsonl").write_text(json.dumps(new[0]) + "\n")
    bad = subprocess.run([sys.executable, str(script), str(tmp_path / "short.jsonl"), "--against",
                          str(tmp_path / "base.jsonl")], capture_output=True, text=True)
    assert bad.returncode != 0 and "3 and 1 episodes" in bad.stderr and "Traceback" not in bad.stderr
