"""Sub-instruction <-> sub-path alignment of a route, the one rule ingest and the navigator share.

FGR2R's human `chunk_view` exists for val_seen only, so the graph's durations (STEP n_actions), the
viewpoint where each subtask ends (its end objects) and the navigator's training targets all come
from this rule. `even` (the default): a piece that only says to stop covers no edge; the path's
edges are shared evenly among the other pieces, the first ones taking the remainder. `words` shares
them in proportion to the pieces' word counts instead (measured against FGR2R, not used).
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from kg_schema.instructions import words

# A sub-instruction that only says to stop: it covers no path edge.
BARE_STOP = re.compile(
    r"^(?:(?:and|then)\s+)*(?:stop|wait|halt|pause|stay|remain|stand still)"
    r"(?:\s+(?:here|there|right there|now|and wait|and wait there))?[\s.!]*$", re.I)

STRATEGIES = ("words", "even")


def edge_counts(pieces: Sequence[str], n_edges: int, strategy: str = "even") -> list[int]:
    """Edges per piece (sums to n_edges when there is a piece); see the module docstring."""
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy must be one of {STRATEGIES}, got {strategy!r}")
    if not pieces:
        return []
    moving = [i for i, t in enumerate(pieces) if not BARE_STOP.match(t.strip())] or list(range(len(pieces)))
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


def spans(edges: Sequence[int]) -> list[tuple[int, int]]:
    """[start, end] path indices (0-based, inclusive) of pieces covering `edges` edges each in turn;
    consecutive pieces share their boundary viewpoint, as FGR2R's `chunk_view` does 1-based."""
    out, at = [], 0
    for n in edges:
        out.append((at, at + n))
        at += n
    return out


def align(pieces: Sequence[str], n_edges: int, strategy: str = "even") -> list[tuple[int, int]]:
    """[start, end] path indices of each piece under the rule."""
    return spans(edge_counts(pieces, n_edges, strategy))
