"""The figure of docs/navigation.md: SR of the ablation rows and of the backtracking threshold sweep,
drawn from `eventkg eval nav --json` outputs (one file per row).

    python -m evaluation.nav_plot ROWS_DIR docs/img/nav-learned-ablation.png [EXTRA_DIR LABEL]

ROWS_DIR holds `<dataset>_<row>.json` files; rows: base, base_bt, planD, planS, planF, planD_bt,
planS_bt, planF_bt, bt_x015, base_bt (x = 0.25), bt_x035. Missing files are left out of the figure; without a base
file the base row is the one a base_bt run with the preset `audit` paired with; a row no dataset has is
not drawn. EXTRA_DIR (another
model's rows, e.g. a seed ensemble's base and sweep rows) is drawn in the sweep panel as LABEL.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

ABLATION = [("base", "base"), ("planD", "+planD"), ("planS", "+planS"), ("planF", "+planF"),
            ("planD_bt", "+planD\n+backtrack"), ("planS_bt", "+planS\n+backtrack"),
            ("planF_bt", "+planF\n+backtrack"), ("base_bt", "base\n+backtrack")]
SWEEP = [("bt_x015", 0.15), ("base_bt", 0.25), ("bt_x035", 0.35)]
DATASETS = (("r2r", "R2R"), ("rev", "REVERIE"))


def _row(rows: Path, dataset: str, name: str) -> dict[str, Any] | None:
    file = rows / f"{dataset}_{name}.json"
    found = json.loads(file.read_text()) if file.is_file() and file.stat().st_size else None
    if found is None and name == "base":
        # An `audit` run holds its paired row without backtracking.
        with_bt = _row(rows, dataset, "base_bt")
        found = ((with_bt or {}).get("backtrack_audit") or {}).get("paired", {}).get("without_backtracking")
    return found


def plot(rows: Path, out: Path, extra: Path | None = None, extra_label: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12.5, 4), gridspec_kw={"width_ratios": [2.2, 1]})
    width = 0.38
    # Only the rows some dataset has, side by side (a missing row leaves no gap).
    shown = [(name, text) for name, text in ABLATION if any(_row(rows, ds, name) for ds, _ in DATASETS)]
    for k, (ds, label) in enumerate(DATASETS):
        xs, ys, names = [], [], []
        for i, (name, text) in enumerate(shown):
            r = _row(rows, ds, name)
            if r is not None:
                xs.append(i + (k - 0.5) * width)
                ys.append(100 * r["sr"])
                names.append(text)
        bars = axes[0].bar(xs, ys, width, label=f"{label} (learned model)")
        axes[0].bar_label(bars, fmt="%.1f", fontsize=7)
        base = _row(rows, ds, "base")
        if base is not None:
            for b, style in (("random", ":"),):
                if b in base.get("baselines", {}):
                    axes[0].axhline(100 * base["baselines"][b]["sr"], color=f"C{k}", ls=style, lw=0.8,
                                    label=f"{label} {b} baseline")
        sweep = [(x, _row(rows, ds, name)) for name, x in SWEEP]
        points = [(x, 100 * r["sr"]) for x, r in sweep if r is not None]
        if points:
            axes[1].plot(*zip(*points, strict=True), marker="o", color=f"C{k}", label=f"{label} base +backtrack")
        if base is not None:
            axes[1].axhline(100 * base["sr"], color=f"C{k}", ls="--", lw=0.8, label=f"{label} base (no backtrack)")
        if extra is not None:
            more = [(x, _row(extra, ds, name)) for name, x in SWEEP]
            points = [(x, 100 * r["sr"]) for x, r in more if r is not None]
            if points:
                axes[1].plot(*zip(*points, strict=True), marker="s", ls="-.", color=f"C{k}",
                             label=f"{label} {extra_label} +backtrack")
            extra_base = _row(extra, ds, "base")
            if extra_base is not None:
                axes[1].axhline(100 * extra_base["sr"], color=f"C{k}", ls=":", lw=0.8,
                                label=f"{label} {extra_label} base")
    axes[0].set_xticks(range(len(shown)), [t for _, t in shown], fontsize=8)
    axes[0].set_ylabel("SR (%) val_seen")
    axes[0].set_title("Ablation (text-only Matterport3D graphs)")
    axes[0].set_ylim(0, axes[0].get_ylim()[1] * 1.35)
    axes[0].legend(fontsize=7, loc="upper center", ncol=2)
    axes[1].set_xlabel("backtracking threshold x")
    axes[1].set_ylabel("SR (%)")
    axes[1].set_title("Threshold sweep")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)


def main(argv: list[str]) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m evaluation.nav_plot",
                                     description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("rows", type=Path, help="folder of <dataset>_<row>.json files (eval nav --json)")
    parser.add_argument("out", type=Path, help="the PNG to write")
    parser.add_argument("extra", type=Path, nargs="?", help="another model's rows, drawn in the sweep panel")
    parser.add_argument("label", nargs="?", default="", help="EXTRA's label")
    args = parser.parse_args(argv)
    if not args.rows.is_dir():
        parser.error(f"{args.rows} is not a folder")
    plot(args.rows, args.out, args.extra, args.label)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
