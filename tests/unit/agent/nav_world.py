"""A hand-made Matterport3D-style data folder for the navigation tests (connectivity, BBox, R2R/REVERIE).

Viewpoints (x, y, z metres; +y is heading 0, x is to the right):
    c (0, 5, 0)      goal; BBox: object 7 "coffee#table" visible in view 13
    b (0, 3.5, 0)    BBox: object 7 listed with an empty visible_pos, object 9 "chair"
    a (0, 2, 0)      no BBox file; exactly 3.0 m from c along the graph
    s (0, 0, 0)      start; BBox: "sofa" seen east (view 15 = row 1, heading step 3), "kitchen#cabinet" west
    l (-2, 0, 0), r (2, 0, 0)  left and right of s
    u (0, 3, 1.5)    above a (stairs up)
    x (0, 7, 0)      excluded: unobstructed from c but must not be a node
Edges: s-a, a-b, b-c, s-l, s-r, a-u, c-x (dropped). Shortest s -> c = 5.0 m.
"""

from __future__ import annotations

import json
from pathlib import Path

SCAN = "testScan01"
POS = {"s": (0, 0, 0), "a": (0, 2, 0), "b": (0, 3.5, 0), "c": (0, 5, 0), "l": (-2, 0, 0), "r": (2, 0, 0),
       "u": (0, 3, 1.5), "x": (0, 7, 0)}
EDGES = [("s", "a"), ("a", "b"), ("b", "c"), ("s", "l"), ("s", "r"), ("a", "u"), ("c", "x")]
# Viewpoint ids as long as real ones, so that a leak would be recognisable.
VP = {k: f"{k * 4}{i:028x}" for i, k in enumerate(POS)}
R2R_INSTRUCTION = "Walk straight ahead past the chair and stop at the coffee table."


def pose(x: float, y: float, z: float) -> list[float]:
    return [1, 0, 0, x, 0, 1, 0, y, 0, 0, 1, z, 0, 0, 0, 1]


def write_world(root: Path, extra_r2r: list[dict] | None = None) -> Path:
    names = list(POS)
    entries = []
    for k in names:
        free = [any({k, m} == set(e) for e in EDGES) for m in names]
        entries.append({"image_id": VP[k], "pose": pose(*POS[k]), "included": k != "x", "visible": free,
                        "unobstructed": free, "height": 1.5})
    conn = root / "mp3d" / "connectivity"
    conn.mkdir(parents=True)
    (conn / f"{SCAN}_connectivity.json").write_text(json.dumps(entries))
    bbox = root / "reverie" / "BBox"
    bbox.mkdir(parents=True)
    boxes = {
        "c": {"7": {"name": "coffee#table", "visible_pos": [13], "bbox2d": [[0, 0, 1, 1]]}},
        "b": {"7": {"name": "coffee#table", "visible_pos": [], "bbox2d": []},
              "9": {"name": "chair", "visible_pos": [12], "bbox2d": [[0, 0, 1, 1]]}},
        "s": {"3": {"name": "sofa", "visible_pos": [15], "bbox2d": [[0, 0, 1, 1]]},
              "4": {"name": "kitchen#cabinet", "visible_pos": [9, 21], "bbox2d": [[0, 0, 1, 1]] * 2}},
    }
    for k, objs in boxes.items():
        (bbox / f"{SCAN}_{VP[k]}.json").write_text(json.dumps({VP[k]: objs}))
    path = [VP[k] for k in "sabc"]
    (root / "r2r").mkdir()
    r2r = [{"path_id": 1, "scan": SCAN, "path": path, "heading": 0.0, "distance": 5.0,
            "instructions": [R2R_INSTRUCTION, "Turn left and wait there."]}, *(extra_r2r or [])]
    (root / "r2r" / "R2R_val_seen.json").write_text(json.dumps(r2r))
    (root / "r2r" / "R2R_train.json").write_text(json.dumps(r2r[:1]))
    reverie = [{"id": "1_7", "path_id": 1, "objId": 7, "scan": SCAN, "path": path, "heading": 0.0,
                "instructions": ["Go to the living room and wipe the coffee table"],
                "instructions_l": [R2R_INSTRUCTION]}]
    for split in ("val_seen", "train"):
        (root / "reverie" / f"REVERIE_{split}.json").write_text(json.dumps(reverie))
    return root
