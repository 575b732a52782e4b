"""Scoring the sub-instruction <-> sub-path rule (`kg_schema.alignment`) against FGR2R's human one.

`accuracy_vs_fgr2r` runs the rule on FGR2R's own human sub-instructions and compares each piece's
end with its `chunk_view`.
"""

from __future__ import annotations

import ast
import json
from pathlib import Path
from typing import Any

from kg_schema.alignment import STRATEGIES, align, edge_counts

__all__ = ["STRATEGIES", "accuracy_vs_fgr2r", "align", "edge_counts"]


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
