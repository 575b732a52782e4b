"""Readers on slices of the real datasets, checked against the source JSON read here independently."""

from __future__ import annotations

import json
import shutil
from collections import Counter
from pathlib import Path

import pytest

from kg_schema.alignment import edge_counts
from kg_schema.errors import BadInput
from kg_schema.graph import Dataset
from services.ingest.readers import read_alfred, read_all, read_dataset, read_fgr2r, read_r2r, read_reverie
from services.ingest.readers.r2r import goal_task
from services.ingest.records import ReadReport
from tests.conftest import DATA_DIR

ALFRED_TRAIN = DATA_DIR / "alfred" / "json_2.1.0" / "train"
# One of the 21 train annotations sets with one high_desc fewer than subgoals (two SliceObject in a row).
SLICED = ALFRED_TRAIN / "pick_two_obj_and_place-AppleSliced-None-Microwave-21/trial_T20190909_045706_358954"


def drain(result):
    records, report = result
    records = list(records)
    assert report.records == report.tasks + len(report.skipped)  # nothing silently dropped
    assert report.tasks == len(records)
    return records, report


def expected_alfred(traj: dict) -> list[tuple[str, str, tuple[str, ...], int]]:
    """(action, args, n_actions) per non-NoOp subgoal, computed straight from the JSON."""
    low = Counter(a["high_idx"] for a in traj["plan"]["low_actions"])
    return [(h["discrete_action"]["action"], tuple(h["discrete_action"]["args"]), low[h["high_idx"]])
            for h in traj["plan"]["high_pddl"] if h["discrete_action"]["action"] != "NoOp"]


# ---- ALFRED ---------------------------------------------------------------------------------------

def test_alfred_records_match_the_trajectories():
    files = sorted(ALFRED_TRAIN.glob("*/*/traj_data.json"))[:4]
    n_anns = sum(len(json.loads(f.read_text())["turk_annotations"]["anns"]) for f in files)
    records, report = drain(read_alfred(DATA_DIR, "train", limit=n_anns))
    assert len(records) == n_anns and not report.skipped
    by_id = {r.source_id: r for r in records}
    for f in files:
        traj = json.loads(f.read_text())
        goals = expected_alfred(traj)
        for j, ann in enumerate(traj["turk_annotations"]["anns"]):
            rec = by_id[f"{f.parent.parent.name}/{f.parent.name}/ann{j}"]
            assert rec.dataset is Dataset.ALFRED and rec.split == "train"
            assert rec.text == ann["task_desc"].strip()
            assert rec.task_type == traj["task_type"]
            assert rec.file == str(f.relative_to(DATA_DIR))
            assert [s.text for s in rec.subtasks] == [d.strip() for d in ann["high_descs"]]
            assert [(s.action, s.args, s.n_actions) for s in rec.subtasks] == goals


def test_alfred_subtask_actions_sum_to_the_low_actions_of_non_noop_subgoals():
    f = sorted(ALFRED_TRAIN.glob("*/*/traj_data.json"))[100]
    traj = json.loads(f.read_text())
    records, _ = drain(read_alfred(f, "train"))
    noop = {h["high_idx"] for h in traj["plan"]["high_pddl"] if h["discrete_action"]["action"] == "NoOp"}
    n_low = sum(1 for a in traj["plan"]["low_actions"] if a["high_idx"] not in noop)
    assert all(sum(s.n_actions for s in r.subtasks) == n_low for r in records)


def test_alfred_one_desc_short_merges_the_repeated_subgoal():
    traj = json.loads((SLICED / "traj_data.json").read_text())
    goals = expected_alfred(traj)
    assert goals[-1][:2] == goals[-2][:2] == ("SliceObject", ("apple",))
    records, report = drain(read_alfred(SLICED / "traj_data.json", "train"))
    n_anns = len(traj["turk_annotations"]["anns"])
    assert report.adjusted == {"alfred_merged_repeated_subgoal": n_anns}
    for rec, ann in zip(records, traj["turk_annotations"]["anns"], strict=True):
        assert len(rec.subtasks) == len(goals) - 1 == len(ann["high_descs"])
        last = rec.subtasks[-1]
        merged_actions = goals[-1][2] + goals[-2][2]
        assert (last.action, last.args, last.n_actions) == ("SliceObject", ("apple",), merged_actions)
        assert last.text == ann["high_descs"][-1].strip()


def _write_traj(root: Path, task: str, trial: str, content: object) -> Path:
    path = root / "alfred" / "json_2.1.0" / "train" / task / trial / "traj_data.json"
    path.parent.mkdir(parents=True)
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    return path


def test_alfred_misalignment_rules(tmp_path: Path):
    traj = json.loads((sorted(ALFRED_TRAIN.glob("*/*/traj_data.json"))[0]).read_text())
    goals = expected_alfred(traj)
    descs = traj["turk_annotations"]["anns"][0]["high_descs"]
    assert len({g[:2] for g in goals}) == len(goals)  # no repeated subgoal: the pad rule applies
    traj["turk_annotations"]["anns"] = [
        {"task_desc": "short by one", "high_descs": descs[:-1]},
        {"task_desc": "one extra", "high_descs": [*descs, "and then dance"]},
        {"task_desc": "short by two", "high_descs": descs[:-2]},
    ]
    _write_traj(tmp_path, "t", "trial", traj)
    records, report = drain(read_alfred(tmp_path, "train"))
    assert report.adjusted == {"alfred_padded_template": 1, "alfred_dropped_extra_desc": 1}
    assert len(report.skipped) == 1
    assert report.skipped[0].endswith(f"t/trial/ann2: {len(descs) - 2} high_descs for {len(goals)} subgoals")
    padded, dropped = records
    assert [s.text for s in padded.subtasks[:-1]] == [d.strip() for d in descs[:-1]]
    action, args, _ = goals[-1]
    assert padded.subtasks[-1].action == action and args[0] in padded.subtasks[-1].text
    assert [s.text for s in dropped.subtasks] == [d.strip() for d in descs]


def test_alfred_malformed_records_are_reported_and_skipped(tmp_path: Path):
    good = json.loads((sorted(ALFRED_TRAIN.glob("*/*/traj_data.json"))[0]).read_text())
    anns = good["turk_annotations"]["anns"]
    bad_anns = json.loads(json.dumps(good))
    bad_anns["turk_annotations"]["anns"] = [
        {"high_descs": anns[0]["high_descs"]},                      # no task_desc
        {"task_desc": "x", "high_descs": "not a list"},             # wrong type
        {"task_desc": "  ", "high_descs": anns[0]["high_descs"]},   # empty text
        {"task_desc": "x", "high_descs": [*anns[0]["high_descs"][:-1], 7]},
        anns[0],
    ]
    no_plan = {k: v for k, v in good.items() if k != "plan"}
    wrong_args = json.loads(json.dumps(good))
    wrong_args["plan"]["high_pddl"][0]["discrete_action"]["args"] = "apple"
    files = {
        "a_good": _write_traj(tmp_path, "a_good", "t1", good),
        "b_invalid": _write_traj(tmp_path, "b_invalid", "t1", '{"plan": [1, 2'),
        "c_noplan": _write_traj(tmp_path, "c_noplan", "t1", no_plan),
        "d_anns": _write_traj(tmp_path, "d_anns", "t1", bad_anns),
        "e_args": _write_traj(tmp_path, "e_args", "t1", wrong_args),
        "f_list": _write_traj(tmp_path, "f_list", "t1", "[1, 2]"),
    }
    records, report = drain(read_alfred(tmp_path, "train"))
    expected = [f"a_good/t1/ann{j}" for j in range(len(anns))] + ["d_anns/t1/ann4"]
    assert [r.source_id for r in records] == expected
    skipped = report.skipped
    rel = {k: str(v.relative_to(tmp_path)) for k, v in files.items()}
    assert skipped[0].startswith(f"{rel['b_invalid']}: b_invalid/t1: not valid JSON")
    assert skipped[1] == f"{rel['c_noplan']}: c_noplan/t1: no plan"
    assert [s.split(": ")[1] for s in skipped[2:6]] == [f"d_anns/t1/ann{j}" for j in range(4)]
    assert "task_desc" in skipped[2] and "high_descs" in skipped[3] and "task_desc" in skipped[4]
    assert skipped[6].startswith(f"{rel['e_args']}: e_args/t1: ") and "wrong types" in skipped[6]
    assert skipped[7] == f"{rel['f_list']}: f_list/t1: not a JSON object"
    assert len(skipped) == 8


def test_alfred_full_valid_seen_and_split_alias():
    records, report = drain(read_alfred(DATA_DIR, "val_seen"))
    assert report.split == "valid_seen" and len(report.files) == 251
    assert len(records) == 820 and not report.skipped  # README: 251 trajectories / 820 annotations
    assert len({r.source_id for r in records}) == 820


# ---- R2R ------------------------------------------------------------------------------------------

def _words(text: str) -> list[str]:
    return [w for w in "".join(c.lower() if c.isalnum() else " " for c in text).split()]


def test_r2r_records_match_the_paths():
    items = json.loads((DATA_DIR / "r2r" / "R2R_train.json").read_text())[:10]
    n = sum(len(i["instructions"]) for i in items)
    records, _ = drain(read_r2r(DATA_DIR, "train", limit=n))
    expected_ids = [f"{i['path_id']}_{k}" for i in items for k in range(len(i["instructions"]))]
    assert [r.source_id for r in records] == expected_ids
    by_id = {r.source_id: r for r in records}
    for item in items:
        for k, paragraph in enumerate(item["instructions"]):
            rec = by_id[f"{item['path_id']}_{k}"]
            assert rec.scan == item["scan"] and rec.path == tuple(item["path"])
            assert rec.file == "r2r/R2R_train.json" and rec.split == "train"
            # The subtasks are the paragraph, cut into pieces, in order.
            assert _words(" ".join(s.text for s in rec.subtasks)) == _words(paragraph)
            assert sum(s.n_actions for s in rec.subtasks) == len(item["path"]) - 1
            assert rec.text and rec.text == goal_task(paragraph, [s.text for s in rec.subtasks])
            assert all(s.action is None and s.args is None for s in rec.subtasks)


def test_r2r_full_val_seen_with_alfred_split_name():
    records, report = drain(read_dataset(Dataset.R2R, DATA_DIR, "valid_seen"))
    assert report.split == "val_seen" and len(records) == 1021 and not report.skipped


def test_goal_task_rule():
    assert goal_task("", ["Walk down the hall", "Stop in front of the drawers at the end of the hall"]) == \
        "go to the drawers at the end of the hall"
    assert goal_task("", ["Exit the room", "wait at the bottom of the stairs, facing the door"]) == \
        "go to the bottom of the stairs"
    assert goal_task("", ["Walk into the bedroom", "and stop"]) == "walk into the bedroom"
    assert goal_task("", ["Go left", "and then wait there"]) == "go left"
    assert goal_task("Wait.", []) == "wait"


def test_edge_counts_even():
    assert edge_counts(["a", "b", "stop"], 5) == [3, 2, 0]   # bare stops cover no edge
    assert edge_counts(["a", "b", "c"], 4) == [2, 1, 1]
    assert edge_counts(["wait there", "stop"], 2) == [1, 1]  # only stops: spread over all
    assert edge_counts(["a", "b"], 0) == [0, 0]
    assert edge_counts([], 3) == []


def _write_items(path: Path, items: object) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(items))
    return path


def test_r2r_malformed_records_are_reported_and_skipped(tmp_path: Path):
    good = json.loads((DATA_DIR / "r2r" / "R2R_val_seen.json").read_text())[0]
    items = [
        {k: v for k, v in good.items() if k != "path_id"},
        {**good, "path_id": 1, "path": "abc"},
        {**good, "path_id": 2, "instructions": "Walk ahead."},
        {**good, "path_id": 3, "instructions": ["Walk ahead.", 5, "   "]},
        {**good, "path_id": 4, "scan": ""},
        "not an object",
        good,
    ]
    _write_items(tmp_path / "r2r" / "R2R_train.json", items)
    records, report = drain(read_r2r(tmp_path, "train"))
    assert [r.source_id for r in records] == ["3_0"] + [f"{good['path_id']}_{i}"
                                                        for i in range(len(good["instructions"]))]
    f = "r2r/R2R_train.json"
    assert report.skipped == [
        f"{f}: #0: no path_id",
        f"{f}: 1: path missing or not a non-empty list of viewpoint ids",
        f"{f}: 2: instructions missing or not a list",
        f"{f}: 3_1: instruction is not a non-empty string",
        f"{f}: 3_2: instruction is not a non-empty string",
        f"{f}: 4: scan missing or empty",
        f"{f}: #5: not a JSON object",
    ]


@pytest.mark.parametrize("reader", [read_r2r, read_reverie])
def test_invalid_json_file_raises_bad_input_naming_it(tmp_path: Path, reader):
    for name in ("r2r/R2R_train.json", "reverie/REVERIE_train.json"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text('[{"path_id": 1,')
    with pytest.raises(BadInput, match=r"(R2R|REVERIE)_train\.json is not valid JSON"):
        reader(tmp_path, "train")
    for name in ("r2r/R2R_train.json", "reverie/REVERIE_train.json"):
        (tmp_path / name).write_text('{"path_id": 1}')
    with pytest.raises(BadInput, match="does not hold a JSON list"):
        reader(tmp_path, "train")


@pytest.mark.parametrize("dataset", list(Dataset))
def test_wrong_paths_raise_bad_input_naming_the_path(tmp_path: Path, dataset: Dataset):
    missing = tmp_path / "nowhere"
    with pytest.raises(BadInput, match=str(missing)):
        read_dataset(dataset, missing, "train")
    with pytest.raises(BadInput, match=str(tmp_path)):  # the root exists, the dataset's file does not
        read_dataset(dataset, tmp_path, "train")


def test_dispatcher_names_and_limits():
    assert read_all("r2r", DATA_DIR, "val_seen", limit=0)[0] == []
    assert len(read_all("reverie", DATA_DIR, "val_seen", limit=5)[0]) == 5
    with pytest.raises(BadInput, match="unknown dataset"):
        read_dataset("fgr2r", DATA_DIR, "val_seen")
    with pytest.raises(BadInput, match="limit"):
        read_dataset(Dataset.ALFRED, DATA_DIR, "train", limit=-1)


# ---- REVERIE --------------------------------------------------------------------------------------

def test_reverie_pairs_goals_with_route_paragraphs():
    items = json.loads((DATA_DIR / "reverie" / "REVERIE_val_seen.json").read_text())
    records, report = drain(read_reverie(DATA_DIR, "val_seen"))
    assert len(records) == sum(len(i["instructions"]) for i in items) == 1423
    unused = sum(max(0, len(i["instructions_l"]) - len(i["instructions"])) for i in items)
    reused = sum(max(0, len(i["instructions"]) - len(i["instructions_l"])) for i in items)
    assert report.adjusted.get("reverie_route_unused", 0) == unused
    assert report.adjusted.get("reverie_route_reused", 0) == reused
    by_id = {r.source_id: r for r in records}
    for item in items[:40]:
        routes = item["instructions_l"]
        for i, goal in enumerate(item["instructions"]):
            rec = by_id[f"{item['id']}_{i}"]
            assert rec.dataset is Dataset.REVERIE and rec.text == goal.strip()
            assert _words(" ".join(s.text for s in rec.subtasks)) == _words(routes[i % len(routes)])
            assert sum(s.n_actions for s in rec.subtasks) == len(item["path"]) - 1
            assert rec.scan == item["scan"] and rec.path == tuple(item["path"])


def test_reverie_malformed_records(tmp_path: Path):
    good = json.loads((DATA_DIR / "reverie" / "REVERIE_val_seen.json").read_text())[0]
    items = [{**good, "id": "x1", "instructions_l": []}, {**good, "id": "x2", "instructions": [None, "Go."]},
             {k: v for k, v in good.items() if k != "id"}]
    _write_items(tmp_path / "REVERIE_train.json", items)
    records, report = drain(read_reverie(tmp_path, "train"))
    assert [r.source_id for r in records] == ["x2_1"]
    f = "REVERIE_train.json"
    assert report.skipped == [f"{f}: x1: instructions_l is empty or holds an empty or non-string paragraph",
                              f"{f}: x2_0: instruction is not a non-empty string",
                              f"{f}: #2: no id"]


# ---- FGR2R ----------------------------------------------------------------------------------------

def test_fgr2r_gives_human_subtasks_with_chunk_view_edges():
    records, report = drain(read_fgr2r(DATA_DIR, "valid_seen"))
    assert len(records) == 1020 and report.skipped == [
        "fgr2r/FGR2R_val_seen.json: 757_3: no human sub-instructions for this instruction"]
    assert sum(len(r.subtasks) for r in records) == 3775  # README: 3,775 sub-instructions
    first = json.loads((DATA_DIR / "fgr2r" / "FGR2R_val_seen.json").read_text())[0]
    rec = records[0]
    assert rec.source_id == f"{first['path_id']}_0" and rec.dataset is Dataset.R2R
    assert [s.n_actions for s in rec.subtasks] == [e - s for s, e in first["chunk_view"][0]]
    assert [s.text for s in rec.subtasks] == ["Exit the bedroom", "cross the room to the left",
                                              "and stop near the room divider on the left"]


def test_report_type_is_the_contract():
    _, report = read_r2r(DATA_DIR, "val_seen", limit=1)
    assert isinstance(report, ReadReport) and report.dataset is Dataset.R2R


def test_reader_accepts_the_dataset_folder(tmp_path: Path):
    shutil.copy(DATA_DIR / "r2r" / "R2R_val_seen.json", tmp_path / "R2R_val_seen.json")
    records, _ = drain(read_r2r(tmp_path, "val_seen", limit=3))
    assert records[0].file == "R2R_val_seen.json"


def _names_at(scan: str, viewpoint: str) -> tuple[str, ...]:
    """The BBox file read here independently: names of objects with a non-empty visible_pos."""
    file = DATA_DIR / "reverie" / "BBox" / f"{scan}_{viewpoint}.json"
    if not file.exists():
        return ()
    data = json.loads(file.read_text()).get(viewpoint) or {}
    return tuple(sorted({" ".join(o["name"].replace("#", " ").split()) for o in data.values() if o["visible_pos"]}))


@pytest.mark.parametrize("reader", [read_r2r, read_reverie])
def test_vln_end_objects_are_the_boxes_where_each_share_of_the_path_ends(reader):
    records, report = drain(reader(DATA_DIR, "train", limit=60))
    assert "end_objects_unknown" not in report.adjusted
    empty = 0
    for rec in records:
        at = 0
        for sub in rec.subtasks:
            at += sub.n_actions
            assert sub.end_objects == _names_at(rec.scan, rec.path[at])
            empty += sub.end_objects == ()
        assert rec.subtasks[-1].end_objects == _names_at(rec.scan, rec.path[-1])  # the last ends at the goal
    assert empty  # viewpoints without boxes are valid ends with no objects


def test_vln_end_objects_are_unknown_without_the_box_folder(tmp_path: Path):
    items = json.loads((DATA_DIR / "r2r" / "R2R_train.json").read_text())[:2]
    _write_items(tmp_path / "r2r" / "R2R_train.json", items)
    records, report = drain(read_r2r(tmp_path, "train"))
    assert records and all(s.end_objects is None for r in records for s in r.subtasks)
    assert report.adjusted["end_objects_unknown"] == len(records)


def test_alfred_end_objects_are_the_subgoal_objects():
    records, _ = drain(read_alfred(SLICED.parent.parent.parent, "train", limit=30))
    for rec in records:
        for sub in rec.subtasks:
            assert sub.end_objects == tuple(sorted(set(sub.args)))
