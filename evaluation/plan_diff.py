"""`eventkg eval plan-diff A B`: where two navigation runs planned differently, episode by episode.

A and B are `eval nav --episodes` files of the same episodes (for instance planS and planF, both with
backtracking). An episode's plan is the sequence of subtask texts its pieces executed, re-plans
included; two plans differ when those sequences do (compared as the agent received them, spaces
collapsed). For the episodes that differ the report gives where the first difference is (at a re-plan
in either run, or at a step both planned with /v1/plan/next) and both runs' SR on them; over all
episodes, the SR difference B - A with a bootstrap interval over scans (`cluster_bootstrap`: episodes
of one house are not independent).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import ValidationError

from evaluation.nav_episodes_file import EPISODES, NavEpisodeRecord
from kg_schema.errors import BadInput
from services.agent.metrics import cluster_bootstrap


def read_episodes(path: Path) -> dict[str, NavEpisodeRecord]:
    """The episodes of an `eval nav --episodes` file by instruction id; BadInput naming the file."""
    try:
        records = EPISODES.validate_json(Path(path).read_bytes())
    except OSError as exc:
        raise BadInput(f"{path}: cannot read it: {exc.strerror or exc}") from None
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise BadInput(f"{path}: not an `eval nav --episodes` file: record {where}: {first['msg']}") from None
    if not records:
        raise BadInput(f"{path}: holds no episodes")
    by_id: dict[str, NavEpisodeRecord] = {}
    for r in records:
        if r.instr_id in by_id:
            raise BadInput(f"{path}: episode {r.instr_id!r} appears twice")
        by_id[r.instr_id] = r
    return by_id


def plan_of(record: NavEpisodeRecord) -> tuple[str, ...]:
    return tuple(" ".join(p.subtask.split()) for p in record.pieces)


def first_difference(a: NavEpisodeRecord, b: NavEpisodeRecord) -> int | None:
    """The index of the first piece whose subtask differs (one plan a prefix of the other: the
    shorter one's length); None when the plans are the same."""
    pa, pb = plan_of(a), plan_of(b)
    if pa == pb:
        return None
    return next((i for i, (x, y) in enumerate(zip(pa, pb, strict=False)) if x != y), min(len(pa), len(pb)))


def compare_plans(a_file: Path, b_file: Path) -> dict[str, Any]:
    a, b = read_episodes(a_file), read_episodes(b_file)
    if a.keys() != b.keys():
        only_a, only_b = sorted(a.keys() - b.keys()), sorted(b.keys() - a.keys())
        raise BadInput(f"{a_file} and {b_file} hold different episodes ({len(only_a)} only in the first, e.g. "
                       f"{only_a[:3]}; {len(only_b)} only in the second, e.g. {only_b[:3]}): run both on the same "
                       "split and limit")
    ids = sorted(a)
    differ: list[str] = []
    at_replan = 0
    for i in ids:
        at = first_difference(a[i], b[i])
        if at is None:
            continue
        differ.append(i)
        pieces = [r.pieces[at] for r in (a[i], b[i]) if at < len(r.pieces)]
        at_replan += any(p.replan for p in pieces)
    n = len(ids)
    sr_a = [a[i].metrics.sr for i in ids]
    sr_b = [b[i].metrics.sr for i in ids]
    interval = cluster_bootstrap([y - x for x, y in zip(sr_a, sr_b, strict=True)], [a[i].scan for i in ids])

    def sr(run: dict[str, NavEpisodeRecord], which: list[str]) -> float | None:
        return round(100 * sum(run[i].metrics.sr for i in which) / len(which), 2) if which else None

    return {
        "a": str(a_file), "b": str(b_file), "episodes": n,
        "plans_differ": len(differ), "plans_differ_share": round(len(differ) / n, 4) if n else None,
        "first_difference_at_replan": at_replan,
        "first_difference_at_next": len(differ) - at_replan,
        "sr_a": sr(a, ids), "sr_b": sr(b, ids),
        "sr_a_where_differ": sr(a, differ), "sr_b_where_differ": sr(b, differ),
        "success_only_a": sum(a[i].metrics.sr > b[i].metrics.sr for i in ids),
        "success_only_b": sum(b[i].metrics.sr > a[i].metrics.sr for i in ids),
        "sr_difference_scan_interval": [round(100 * v, 2) for v in interval] if interval is not None else None,
        "differ_samples": differ[:10],
    }


def format_diff(r: dict[str, Any]) -> str:
    interval = r["sr_difference_scan_interval"]
    return (f"A {r['a']}\nB {r['b']}\n"
            f"  {r['episodes']} episodes; plans differ on {r['plans_differ']} ({r['plans_differ_share']:.2%}): "
            f"first at a re-plan {r['first_difference_at_replan']}, at a next step "
            f"{r['first_difference_at_next']}\n"
            f"  SR A {r['sr_a']}  B {r['sr_b']}  (B - A 95% interval over scans: "
            f"{'-' if interval is None else f'{interval[0]} .. {interval[1]}'})\n"
            f"  where the plans differ: SR A {r['sr_a_where_differ']}  B {r['sr_b_where_differ']}; "
            f"success only in A {r['success_only_a']}, only in B {r['success_only_b']}")
