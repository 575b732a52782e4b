"""Text normalisation and concept keys."""

from __future__ import annotations

import json
from collections import Counter

import pytest

from kg_schema.graph import Dataset
from kg_schema.records import Subtask
from services.ingest.normalize import CONCEPT_VERBS, concept_key, normalise_text
from services.ingest.readers import read_alfred, read_all
from tests.conftest import DATA_DIR


@pytest.mark.parametrize(("text", "expected"), [
    ("Pick up the apple on the counter.", "pick up apple on counter"),
    ("  Walk   an extra step, then STOP!  ", "walk extra step then stop"),
    ("Go to the den's door (a red one)", "go to dens door red one"),
    ("kitchen/dining room", "kitchen dining room"),
    ("The", ""),
])
def test_normalise_text(text: str, expected: str):
    assert normalise_text(text) == expected
    assert normalise_text(expected) == expected  # idempotent


def test_alfred_concept_is_the_subgoal():
    def key(action: str, *args: str) -> str:
        return concept_key(Dataset.ALFRED, Subtask("some text", action, args))

    assert key("PickupObject", "apple") == "PickupObject apple"
    assert key("PutObject", "apple", "fridge") == "PutObject apple fridge"
    assert key("GotoLocation", "countertop") == "GotoLocation countertop"
    assert concept_key("alfred", Subtask("Walk to the fridge")) == "go fridge"  # no subgoal: from the text


def test_alfred_concepts_of_a_real_trajectory():
    f = sorted((DATA_DIR / "alfred/json_2.1.0/train").glob("*/*/traj_data.json"))[0]
    traj = json.loads(f.read_text())
    expected = [" ".join([h["discrete_action"]["action"], *h["discrete_action"]["args"]])
                for h in traj["plan"]["high_pddl"] if h["discrete_action"]["action"] != "NoOp"]
    records, _ = read_alfred(f, "train")
    assert [concept_key(Dataset.ALFRED, s) for s in next(iter(records)).subtasks] == expected


@pytest.mark.parametrize(("text", "key"), [
    ("Go to the kitchen", "go kitchen"),
    ("Walk straight into the kitchen", "enter kitchen"),
    ("and turn left", "turn left"),
    ("Make a right", "turn right"),
    ("take the first left into the bedroom", "turn left"),
    ("Exit the bedroom through the double doors", "exit bedroom"),
    ("Walk out of the bathroom", "exit bathroom"),
    ("walk past the table", "walk_past table"),
    ("Continue passed the couches", "walk_past couches"),
    ("Stop in front of the sink", "stop sink"),
    ("wait at the top of the stairs", "stop stairs"),
    ("Walk up the stairs", "go_up stairs"),
    ("descend the stairs", "go_down stairs"),
    ("Walk down the hallway", "go hallway"),
    ("Walk into the living room", "enter living_room"),
    ("and go into the next room", "enter room"),
    ("Wait there", "stop"),
    ("Go straight", "go straight"),
    ("Turn around", "turn around"),
    ("towards the couch", "go couch"),
])
def test_vln_concept_keys(text: str, key: str):
    assert concept_key(Dataset.R2R, Subtask(text)) == key
    assert concept_key(Dataset.REVERIE, Subtask(text)) == key


def test_vln_concepts_on_real_data_use_canonical_verbs_and_are_deterministic():
    records, _ = read_all(Dataset.R2R, DATA_DIR, "val_seen")
    subtasks = [s for r in records for s in r.subtasks]
    keys = [concept_key(Dataset.R2R, s) for s in subtasks]
    assert keys == [concept_key(Dataset.R2R, s) for s in subtasks]
    assert {k.split()[0] for k in keys} <= set(CONCEPT_VERBS)
    counts = Counter(keys)
    # Conceptualisation generalises: far fewer concepts than distinct subtask texts, led by turns.
    assert len(counts) < len({normalise_text(s.text) for s in subtasks}) / 2
    assert {"turn left", "turn right"} <= {k for k, _ in counts.most_common(5)}
