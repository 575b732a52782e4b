"""Where goal-only ALFRED plans go wrong: the first step at which a plan leaves the gold one.

`eventkg eval plan --plans FILE` (and `scripts/tune_plan.py --plans PREFIX`) write one JSON line
per episode (`episode_row`); `scripts/plan_errors.py FILE` prints the breakdown (`breakdown`,
`format_breakdown`). A failed plan is classified at its first divergence from the gold subgoals:
- `shape`: a different action there (or the plan stops early / goes on): the chain's shape;
- `location`: both navigate, to different targets; `first location` when it is step 0 (where the
  object lies, the scene's);
- an argument: same action, different args, named by the role the gold arg plays in ALFRED's own
  reading of the goal (`pddl_params`): object, receptacle, movable receptacle, lamp, else knife
  or other.
`only first location`: the plan is exact once its first navigation target is the gold one.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from kg_schema.records import Subgoal
from services.planner.alfred.vocabulary import KNIVES

GOTO = "gotolocation"
SHAPE = "shape"
FIRST_LOCATION = "first location"
LATER_LOCATION = "later location"
KINDS = (SHAPE, FIRST_LOCATION, LATER_LOCATION, "object", "receptacle", "movable receptacle", "lamp", "knife",
         "other arg")
_ROLE_OF_FRAME = (("obj", "object"), ("recep", "receptacle"), ("mrecep", "movable receptacle"), ("toggle", "lamp"))


def first_divergence(predicted: Sequence[Subgoal | None], gold: Sequence[Subgoal | None]) -> int | None:
    """The first index where the plans differ (None: they are equal)."""
    for i, (p, g) in enumerate(zip(predicted, gold, strict=False)):
        if p != g:
            return i
    return None if len(predicted) == len(gold) else min(len(predicted), len(gold))


def classify(predicted: Sequence[Subgoal | None], gold: Sequence[Subgoal | None],
             gold_frame: Mapping[str, Any] | None = None) -> tuple[int, str] | None:
    """(step index, kind) of the first divergence; None for an exact plan. `gold_frame`: the gold
    roles (`obj`, `recep`, `mrecep`, `toggle`) that name a wrong argument."""
    i = first_divergence(predicted, gold)
    if i is None:
        return None
    if i >= len(predicted) or i >= len(gold):
        return i, SHAPE
    p, g = predicted[i], gold[i]
    if p is None or g is None or p[0] != g[0] or len(p[1]) != len(g[1]):
        return i, SHAPE
    if g[0] == GOTO:
        return i, FIRST_LOCATION if i == 0 else LATER_LOCATION
    gold_arg = next(b for a, b in zip(p[1], g[1], strict=True) if a != b)
    for key, role in _ROLE_OF_FRAME:
        if gold_frame and gold_frame.get(key) == gold_arg:
            return i, role
    return i, "knife" if gold_arg in KNIVES else "other arg"


def only_first_location(predicted: Sequence[Subgoal | None], gold: Sequence[Subgoal | None]) -> bool:
    """The plan is wrong, and right once its first navigation target is the gold one."""
    if not predicted or not gold or list(predicted) == list(gold) or predicted[0] is None or gold[0] is None:
        return False
    return predicted[0][0] == gold[0][0] == GOTO and list(predicted[1:]) == list(gold[1:])


def _plan(steps: Iterable[Subgoal | None]) -> list[list[str] | None]:
    return [None if s is None else [s[0], *s[1]] for s in steps]


def _unplan(steps: Iterable[Sequence[str] | None]) -> list[Subgoal | None]:
    return [None if s is None else (s[0], tuple(s[1:])) for s in steps]


def episode_row(uid: str, text: str, task_type: str | None, scene: str | None,
                gold: Sequence[Subgoal | None], predicted: Sequence[Subgoal | None],
                frame: Mapping[str, Any] | None, gold_frame: Mapping[str, Any] | None) -> dict[str, Any]:
    """One episode's line of the plans file: subgoals as lists `[action, arg, ...]`."""
    return {"uid": uid, "text": text, "task_type": task_type, "scene": scene, "gold": _plan(gold),
            "predicted": _plan(predicted), "frame": dict(frame) if frame else None,
            "gold_frame": dict(gold_frame) if gold_frame else None}


_FRAME_KEYS = ("task_type", "obj", "recep", "mrecep", "toggle", "sliced")


def frame_right(row: Mapping[str, Any]) -> bool | None:
    """The planner's reading of the goal equals ALFRED's (task type and the four roles, sliced)."""
    frame, gold = row.get("frame"), row.get("gold_frame")
    if not frame or not gold:
        return None
    return all(frame.get(k) == gold.get(k) for k in _FRAME_KEYS)


def breakdown(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Counts of the failed plans' first divergences: by task type and kind, by step index and kind,
    how many are only the first location, shape vs arguments, and the frame's share in them."""
    by_type: defaultdict[str, Counter[str]] = defaultdict(Counter)
    by_step: defaultdict[str, Counter[str]] = defaultdict(Counter)
    totals: Counter[str] = Counter()
    for row in rows:
        gold, predicted = _unplan(row["gold"]), _unplan(row["predicted"])
        task_type = row.get("task_type") or "?"
        cls = classify(predicted, gold, row.get("gold_frame"))
        right = frame_right(row)
        by_type[task_type]["episodes"] += 1
        totals["episodes"] += 1
        if cls is None:
            by_type[task_type]["exact"] += 1
            totals["exact"] += 1
            continue
        step, kind = cls
        for counter in (by_type[task_type], totals):
            counter["failed"] += 1
            counter[kind] += 1
            counter["only first location"] += only_first_location(predicted, gold)
            if right is not None:
                counter["frame wrong"] += not right
        by_step[str(step) if step < 4 else "4+"][kind] += 1
    return {"by_task_type": {t: dict(c) for t, c in sorted(by_type.items())}, "by_step": {
        s: dict(c) for s, c in sorted(by_step.items())}, "totals": dict(totals)}


def exact(row: Mapping[str, Any]) -> bool:
    """The row's plan equals its gold plan (the HLP criterion)."""
    return first_divergence(_unplan(row["predicted"]), _unplan(row["gold"])) is None


def won_lost(base: Sequence[Mapping[str, Any]], rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Which plans a change made exact (won) and which it broke (lost), episode by episode: two plans
    files of the same episodes in the same order (a change that re-breaks near ties moves HLP by a few
    plans either way, so the total alone does not say whether it helped)."""
    if len(base) != len(rows):
        raise ValueError(f"the plans files hold {len(base)} and {len(rows)} episodes")
    won: list[str] = []
    lost: list[str] = []
    for n, (b, r) in enumerate(zip(base, rows, strict=True), 1):
        if (b.get("uid"), b.get("text")) != (r.get("uid"), r.get("text")):
            raise ValueError(f"episode {n} differs: {b.get('uid')!r} against {r.get('uid')!r}")
        was, now = exact(b), exact(r)
        if now and not was:
            won.append(str(r.get("uid")))
        elif was and not now:
            lost.append(str(r.get("uid")))
    return {"episodes": len(rows), "exact_base": sum(map(exact, base)), "exact": sum(map(exact, rows)),
            "won": len(won), "lost": len(lost), "won_uids": won, "lost_uids": lost}


def format_breakdown(result: Mapping[str, Any]) -> str:
    """Two Markdown tables: failed plans by task type and first-divergence kind; and by step index."""
    kinds = [k for k in KINDS if result["totals"].get(k)]
    head = ["task type", "episodes", "exact", "failed", *kinds, "only first location", "frame wrong"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    rows = [*result["by_task_type"].items(), ("**all**", result["totals"])]
    for name, c in rows:
        cells = [name, c.get("episodes", 0), c.get("exact", 0), c.get("failed", 0), *(c.get(k, 0) for k in kinds),
                 c.get("only first location", 0), c.get("frame wrong", 0)]
        lines.append("| " + " | ".join(str(x) for x in cells) + " |")
    step_head = ["first divergence at step", "failed", *kinds]
    lines += ["", "| " + " | ".join(step_head) + " |", "|" + "---|" * len(step_head)]
    for step, c in result["by_step"].items():
        cells = [step, sum(c.values()), *(c.get(k, 0) for k in kinds)]
        lines.append("| " + " | ".join(str(x) for x in cells) + " |")
    return "\n".join(lines)
