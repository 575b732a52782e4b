"""How often the agent's target reader (`target_words.read_target`) names REVERIE's target object.

    python scripts/target_reader_accuracy.py --data DIR --split train [--misses 30] [--json]

Over the split's goals whose target is annotated at the goal viewpoint (its BBox file lists the
object): the share whose head word group (the head, its synonyms, a compound's joined form, a part's
object) matches a word of the target's annotated name, the way the target gate and the match
features compare them (`landmark_match`), and the share where any word of the read phrase does.
`--misses N` lists the N commonest (head, target name) pairs of the misses.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.agent.environments.mp3d_graph import Mp3dWorld
from services.agent.heuristic_model import landmark_match
from services.agent.nav_model.target_words import read_target
from services.agent.nav_split import read_episodes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="data root holding reverie/ (with BBox/) and mp3d/")
    ap.add_argument("--split", required=True, help="REVERIE split, e.g. train")
    ap.add_argument("--misses", type=int, default=0, help="list the N commonest misses")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    episodes, errors = read_episodes(args.data, "reverie", args.split)
    world = Mp3dWorld(args.data)
    goals = head = phrase = 0
    misses: Counter[tuple[str, str]] = Counter()
    for ep in episodes:
        target = [o.name for o in world.objects(ep.scan, ep.path[-1]) if o.obj_id == str(ep.obj_id)]
        if not target:
            continue
        goals += 1
        reading = read_target(ep.instruction)
        hit = bool(reading.head) and landmark_match((reading.head,), target) > 0
        head += hit
        phrase += any(landmark_match((g,), target) > 0 for g in reading.phrase)
        if not hit:
            misses[(" ".join(p for g in reading.phrase for p in g) or "-", target[0])] += 1
    result = {"split": args.split, "goals": goals, "skipped_records": len(errors),
              "head_names_target": round(head / goals, 4) if goals else None,
              "phrase_word_names_target": round(phrase / goals, 4) if goals else None,
              "misses": [{"phrase": p, "target": t, "count": n} for (p, t), n in misses.most_common(args.misses)]}
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"REVERIE {args.split}: {goals} goals with the target annotated at the goal ({len(errors)} records skipped)")
    print(f"  the head word names the target: {result['head_names_target']}; any word of the phrase: "
          f"{result['phrase_word_names_target']}")
    for m in result["misses"]:
        print(f"  {m['count']:>5}  read {m['phrase']!r}, annotated {m['target']!r}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
