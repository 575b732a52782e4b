"""What events end near: counting end objects and durations per event and per concept."""

from __future__ import annotations

import pytest

from kg_schema.graph import DURATION_CAP, ENDS_KEPT, Dataset, concept_uid
from services.ingest.end_knowledge import StepEnd, count_ends


def test_counts_per_event_and_pooled_per_concept():
    ends = count_ends(Dataset.R2R, [
        StepEnd("e1", "walk to kitchen", 3, ("sink", "counter", "sink")),  # a name counts once per step
        StepEnd("e1", "walk to kitchen", 2, ("sink",)),
        StepEnd("e2", "walk to kitchen", 2, ()),                           # a viewpoint without boxes
        StepEnd("e3", "walk to kitchen", None, None),                      # not known: out of every share
    ])
    rows = {(r["a"], r["name"]): (r["count"], r["share"]) for r in ends.event_end_rows()}
    assert rows == {("e1", "sink"): (2, 1.0), ("e1", "counter"): (1, 0.5)}
    c = concept_uid(Dataset.R2R, "walk to kitchen")
    concept = {r["name"]: (r["count"], r["share"]) for r in ends.concept_end_rows()}
    assert concept == {"sink": (2, 2 / 3), "counter": (1, 1 / 3)}
    stats = {r["uid"]: r for r in ends.event_rows() + ends.concept_rows()}
    assert stats["e1"]["known"] == 2 and stats["e1"]["duration_counts"] == [0, 0, 1, 1]
    assert stats["e1"]["duration_mean"] == 2.5
    assert stats["e3"] == {"uid": "e3", "known": 0, "source": ends.source, "duration_counts": [],
                           "duration_mean": None}
    assert stats[c]["known"] == 3 and stats[c]["duration_counts"] == [0, 0, 2, 1]
    assert ends.names() == ["counter", "sink"]


def test_only_the_most_frequent_ends_are_kept_and_long_durations_share_the_last_bucket():
    steps = [StepEnd("e", "k", DURATION_CAP + 7, tuple(f"o{j:02d}" for j in range(i + 1)))
             for i in range(ENDS_KEPT + 4)]
    ends = count_ends(Dataset.ALFRED, steps)
    rows = ends.event_end_rows()
    assert len(rows) == ENDS_KEPT
    assert [r["name"] for r in rows[:3]] == ["o00", "o01", "o02"]       # by count, then by name
    assert rows[0]["count"] == ENDS_KEPT + 4 and rows[0]["share"] == 1.0
    (stats,) = ends.event_rows()
    assert len(stats["duration_counts"]) == DURATION_CAP + 1 and stats["duration_counts"][-1] == ENDS_KEPT + 4
    assert stats["duration_mean"] == DURATION_CAP + 7  # the mean is of the actions, not of the buckets


def test_the_same_steps_in_any_order_give_the_same_rows():
    steps = [StepEnd(f"e{i % 3}", f"k{i % 2}", i, (f"o{i % 5}", f"o{i % 7}")) for i in range(40)]
    a, b = count_ends(Dataset.REVERIE, steps), count_ends(Dataset.REVERIE, list(reversed(steps)))
    assert a.event_end_rows() == b.event_end_rows() and a.concept_end_rows() == b.concept_end_rows()
    assert a.event_rows() == b.event_rows()


@pytest.mark.parametrize("dataset", list(Dataset))
def test_every_dataset_names_its_source(dataset):
    assert count_ends(dataset, []).source
