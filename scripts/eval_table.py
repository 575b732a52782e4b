"""Regenerate a table of docs/evaluation.md: one `eventkg eval plan --json` per row, printed as Markdown.

    python scripts/eval_table.py --kg-url http://127.0.0.1:8111 ablation signal [--split valid_seen]

Each row is the command in its `flags` column (plus the common `--alfred/--split/--kg-url/--json`);
the JSON of every run is appended to `--out` (JSON lines) so a table can be re-read without re-running.
Tables: """

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
from pathlib import Path

TABLES: dict[str, list[tuple[str, str]]] = {
    "ablation": [
        ("kg, planD", "--policy kg --mode planD"),
        ("kg, planS", "--policy kg --mode planS"),
        ("kg, planF", "--policy kg --mode planF"),
        ("kg, planD + backtrack", "--policy kg --mode planD --backtrack"),
        ("kg, planS + backtrack", "--policy kg --mode planS --backtrack"),
        ("kg, planF + backtrack", "--policy kg --mode planF --backtrack"),
    ],
    "scene": [
        ("kg, planS + scene", "--policy kg --mode planS --scene"),
        ("kg, planS + scene + backtrack", "--policy kg --mode planS --scene --backtrack"),
        ("kg, planF + scene + backtrack", "--policy kg --mode planF --scene --backtrack"),
    ],
    "graph-weight": [
        ("retrieval off (w = 0, goal_k = 0)", "--policy kg --mode planS --preset retrieval-off"),
        ("L only, no neighbours (w = 0.2, goal_k = 0)",
         "--policy kg --mode planS --preset retrieval-off --set graph_weight=0.2"),
        ("default (w = 0, goal_k = 5)", "--policy kg --mode planS"),
        ("w = 0.2", "--policy kg --mode planS --set graph_weight=0.2"),
        ("w = 0.5", "--policy kg --mode planS --set graph_weight=0.5"),
        ("w = 1", "--policy kg --mode planS --set graph_weight=1"),
    ],
    "goal-k": [
        ("goal_k = 3", "--policy kg --mode planS --set goal_k=3"),
        ("goal_k = 10", "--policy kg --mode planS --set goal_k=10"),
        ("goal_k = 5, chain vote v = 0.3", "--policy kg --mode planS --set chain_weight=0.3"),
    ],
    "calibration": [
        ("nearest train goal, plan copied", "--policy nearest-goal --mode planS"),
        ("ORACLE: gold pddl_params, most common train plan", "--policy oracle-mode-plan"),
        ("ORACLE: kg planS with the gold frame", "--policy kg --mode planS --preset oracle-grounding"),
        ("ORACLE: the same + scene", "--policy kg --mode planS --preset oracle-grounding --scene"),
    ],
    "signal": [
        ("planS + backtrack, oracle signal", "--policy kg --mode planS --backtrack"),
        ("planS + backtrack, R noise only", "--policy kg --mode planS --backtrack --set signal_noise=[0,0.1]"),
        ("planS + backtrack, noise 0.005,0.05", "--policy kg --mode planS --backtrack --set signal_noise=[0.005,0.05]"),
        ("planS + backtrack, noise 0.01,0.1", "--policy kg --mode planS --backtrack --set signal_noise=[0.01,0.1]"),
        ("planS + backtrack, noise 0.02,0.2", "--policy kg --mode planS --backtrack --set signal_noise=[0.02,0.2]"),
        ("planS, no backtrack, noise 0.01,0.1", "--policy kg --mode planS --set signal_noise=[0.01,0.1]"),
    ],
    "named-source": [
        ("planS", "--policy kg --mode planS"),
        ("planS, named source ignored", "--policy kg --mode planS --preset no-named-source"),
    ],
}
__doc__ += ", ".join(TABLES)

HEADER = ("| planner | flags | HLP | interaction | next subtask | replay SR | strict SR | GC | PLWSR | PLWGC | "
          "signal |\n|---|---|---|---|---|---|---|---|---|---|---|")


def pct(x: float) -> str:
    return f"{100 * x:.2f}"


def row(name: str, flags: str, r: dict) -> str:
    rp = r["replay"]
    return (f"| {name} | `{flags}` | {pct(r['hlp_accuracy'])} | {pct(r['interaction_accuracy'])} | "
            f"{pct(r['next_subtask_accuracy'])} | {pct(rp['sr'])} | {pct(rp['strict_sr'])} | {pct(rp['gc'])} | "
            f"{pct(rp['plwsr'])} | {pct(rp['plwgc'])} | {rp['signal']} |")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("tables", nargs="+", choices=sorted(TABLES))
    p.add_argument("--kg-url", required=True)
    p.add_argument("--alfred", default=str(Path(__file__).resolve().parents[1].parent / "shared" / "data"))
    p.add_argument("--split", default="valid_seen")
    p.add_argument("--train-split", default="train")
    p.add_argument("--out", type=Path, default=Path("eval_table.jsonl"), help="JSON lines of every run")
    p.add_argument("--rows", help="only the rows whose name contains one of these comma-separated words "
                   "(row names hold commas: \"kg, planS\" is the words \"kg\" and \" planS\"; use --row)")
    p.add_argument("--row", action="append", default=[], help="only the row of this exact name (repeatable)")
    args = p.parse_args()
    done_runs: dict[str, dict] = {}  # flags -> result: a row repeated in several tables runs once
    for table in args.tables:
        print(f"\n{table} ({args.split})\n\n{HEADER}", flush=True)
        for name, flags in TABLES[table]:
            if args.rows and not any(w in name for w in args.rows.split(",")):
                continue
            if args.row and name not in args.row:
                continue
            if flags in done_runs:
                print(row(name, flags, done_runs[flags]), flush=True)
                continue
            cmd = [sys.executable, "-m", "cli", "eval", "plan", "--alfred", args.alfred, "--split", args.split,
                   "--train-split", args.train_split, "--kg-url", args.kg_url, "--json", "--quiet",
                   *shlex.split(flags)]
            done = subprocess.run(cmd, capture_output=True, text=True, check=False,
                                  cwd=Path(__file__).resolve().parents[1])
            if done.returncode != 0:
                print(f"| {name} | `{flags}` | failed: {done.stderr.strip().splitlines()[-1:]} |", flush=True)
                continue
            result = done_runs[flags] = json.loads(done.stdout)
            with args.out.open("a") as fh:
                fh.write(json.dumps({"table": table, "row": name, "flags": flags, **result}) + "\n")
            print(row(name, flags, result), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
