"""The objects REVERIE's boxes annotate around a Matterport3D viewpoint, read one way for the graph
(what a subtask's end looks like) and for the navigator (what the agent is shown).

File `reverie/BBox/<scan>_<viewpoint>.json`: `{vp: {objId: {name, visible_pos, bbox2d}}}`, the objects
within 3 m annotated in each of the 36 discrete views (view index = row x 12 + heading step). An object
counts when its `visible_pos` is not empty; its name is words (`#` read as a space). A viewpoint
without a file is a viewpoint without annotated objects.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from kg_schema.errors import BadInput

VIEWS_PER_ROW = 12
BBOX_DIR = Path("reverie") / "BBox"


@dataclass(frozen=True)
class ViewObject:
    obj_id: str                 # for the metrics only; never shown to the agent
    name: str                   # words, `#` replaced by spaces
    views: frozenset[int]       # view indices (0-35) it is visible in

    @property
    def headings(self) -> frozenset[int]:
        return frozenset(v % VIEWS_PER_ROW for v in self.views)


def object_name(raw: object) -> str:
    """An annotated name as words: `#` read as a space, spaces collapsed."""
    return " ".join(str(raw or "").replace("#", " ").split())


def bbox_file(bbox_dir: Path, scan: str, viewpoint: str) -> Path:
    return Path(bbox_dir) / f"{scan}_{viewpoint}.json"


def read_objects(file: Path, viewpoint: str) -> tuple[ViewObject, ...]:
    """Objects with a non-empty `visible_pos` in a BBox file, by name; a missing file means none."""
    try:
        data = json.loads(Path(file).read_text())
    except FileNotFoundError:
        return ()
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise BadInput(f"{file} is not a readable BBox file: {exc}") from exc
    if not isinstance(data, dict):
        raise BadInput(f"{file} is not a readable BBox file: not a JSON object")
    out = []
    for obj_id, info in (data.get(viewpoint) or {}).items():
        if not isinstance(info, dict):
            raise BadInput(f"{file}: object {obj_id} of viewpoint {viewpoint} is not a JSON object")
        views = frozenset(int(v) for v in info.get("visible_pos") or ())
        name = object_name(info.get("name"))
        if views and name:
            out.append(ViewObject(str(obj_id), name, views))
    return tuple(sorted(out, key=lambda o: (o.name, o.obj_id)))


def object_names(bbox_dir: Path, scan: str, viewpoint: str) -> tuple[str, ...]:
    """The distinct object names annotated around a viewpoint, sorted (empty without boxes)."""
    return tuple(sorted({o.name for o in read_objects(bbox_file(bbox_dir, scan, viewpoint), viewpoint)}))
