"""Sub-instruction <-> sub-path alignment for training (FGR2R's `chunk_view` exists for val_seen only).

`align(pieces, n_edges)` gives each sub-instruction of a route its `[start, end]` path indices
(0-based, inclusive, consecutive pieces share their boundary viewpoint, as FGR2R's `chunk_view`
does 1-based). The rule (`even`, the default, the one ingest's
`distribute_edges` uses for the graph's n_actions): a piece that only says to stop covers no edge;
the path's edges are shared evenly among the other pieces, the first ones taking the remainder.
`words` shares them in proportion to the pieces' word counts instead (measured, not used).
`accuracy_vs_fgr2r` scores it against FGR2R's human alignment.
"""

from __future__ import annotations

import ast
import json
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from kg_schema.instructions import words

_BARE_STOP = re.compile(
    r"^(?:(?:and|then)\s+)*(?:stop|wait|halt|pause|stay|remain|stand still)"
    r"(?:\s+(?:here|there|right there|now|and wait|and wait there))?[\s.!]*$", re.I)

STRATEGIES = ("words", "even")


def edge_counts(pieces: Sequence[str], n_edges: int, strategy: str = "even") -> list[int]:
    """Edges per piece (sums to n_edges when there is a piece); see the module docstring."""
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy must be one of {STRATEGIES}, got {strategy!r}")
    if not pieces:
        return []
    moving = [i for i, t in enumerate(pieces) if not _BARE_STOP.match(t.strip())] or list(range(len(pieces)))
    n_edges = max(0, n_edges)
    counts = [0] * len(pieces)
    if strategy == "even":
        share, extra = divmod(n_edges, len(moving))
        for rank, i in enumerate(moving):
            counts[i] = share + (1 if rank < extra else 0)
        return counts
    weights = [max(1, len(words(pieces[i]))) for i in moving]
    # One edge each first (while edges last), the rest in proportion to the words.
    base = min(1, n_edges // len(moving)) if n_edges >= len(moving) else 0
    if base:
        for i in moving:
            counts[i] = 1
    left = n_edges - base * len(moving)
    if n_edges < len(moving):  # fewer edges than moving pieces: the longest pieces get them
        order = sorted(range(len(moving)), key=lambda r: (-weights[r], r))[:n_edges]
        for r in order:
            counts[moving[r]] = 1
        return counts
    total = sum(weights)
    exact = [left * w / total for w in weights]
    floors = [int(x) for x in exact]
    rest = left - sum(floors)
    order = sorted(range(len(moving)), key=lambda r: (-(exact[r] - floors[r]), r))[:rest]
    for r in range(len(moving)):
        counts[moving[r]] += floors[r] + (1 if r in order else 0)
    return counts


def align(pieces: Sequence[str], n_edges: int, strategy: str = "even") -> list[tuple[int, int]]:
    """[start, end] path indices (0-based, inclusive) of each piece."""
    spans, at = [], 0
    for n in edge_counts(pieces, n_edges, strategy):
        spans.append((at, at + n))
        at += n
    return spans


def _fgr2r_items(file: Path) -> list[dict[str, Any]]:
    items = json.loads(Path(file).read_text())
    if not isinstance(items, list):
        raise ValueError(f"{file} does not hold a JSON list")
    return items


def accuracy_vs_fgr2r(file: Path, strategy: str = "even") -> dict[str, Any]:
    """The aligner on FGR2R's own human sub-instructions against its `chunk_view`.

    Per sub-instruction: its predicted end viewpoint is exactly the human one (`end_exact`), within one
    viewpoint (`end_within_1`), the same over the pieces that are not an instruction's last
    (`inner_*`: the last always ends at the goal); per instruction: every span exact (`all_exact`). The mean absolute
    end error is in path indices. Instructions whose sub-instruction count differs from `chunk_view`'s
    are skipped and counted."""
    pieces_n = exact = within1 = all_exact = instr = skipped = inner = inner_exact = inner_within1 = 0
    abs_err = 0.0
    for item in _fgr2r_items(file):
        n_edges = len(item["path"]) - 1
        splits = ast.literal_eval(item["new_instructions"])
        for subs, chunks in zip(splits, item["chunk_view"], strict=False):
            if len(subs) != len(chunks):
                skipped += 1
                continue
            texts = [" ".join(tokens) for tokens in subs]
            spans = align(texts, n_edges, strategy)
            instr += 1
            ok = True
            for k, ((_, end), (_, gold_end)) in enumerate(zip(spans, chunks, strict=True)):
                err = abs(end - (gold_end - 1))
                if k < len(spans) - 1:  # the last piece always ends at the goal: the inner ends are the test
                    inner += 1
                    inner_exact += err == 0
                    inner_within1 += err <= 1
                pieces_n += 1
                exact += err == 0
                within1 += err <= 1
                abs_err += err
                ok = ok and err == 0
            all_exact += ok
    return {"file": str(file), "strategy": strategy, "instructions": instr, "sub_instructions": pieces_n,
            "skipped": skipped, "end_exact": exact / max(1, pieces_n), "end_within_1": within1 / max(1, pieces_n),
            "mean_abs_end_error": abs_err / max(1, pieces_n), "all_exact": all_exact / max(1, instr),
            "inner_end_exact": inner_exact / max(1, inner), "inner_end_within_1": inner_within1 / max(1, inner)}
