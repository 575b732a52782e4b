"""`eventkg bench build`'s JSON for one build: the keys docs/benchmarks.md reads, the counts and targets."""

from __future__ import annotations

from bench.build import _result
from services.ingest.pipeline import BuildReport, DatasetSummary


def _summary(dataset: str, events: int, tasks: int) -> DatasetSummary:
    return DatasetSummary(dataset, "train", tasks_read=tasks, tasks_written=tasks, events=events,
                          events_embedded=events, seconds={"embed": 1.0, "load": 2.0})


def test_a_build_reports_the_texts_given_a_vector_and_the_distinct_ones_encoded() -> None:
    report = BuildReport("import", [_summary("r2r", 30, 10), _summary("reverie", 20, 5)],
                         {"read_extract": 1.0, "embed": 2.0, "load": 50.0, "import_tool": 5.0, "total": 700.0},
                         texts_encoded=48)
    out = _result(report)
    assert out["texts_embedded"] == 65 and out["texts_encoded"] == 48
    assert set(out["datasets"]) == {"r2r", "reverie"}
    assert out["datasets"]["r2r"]["embedded"] == 30
    assert out["targets"] == {"build_under_600_s": False, "build_under_360_s": False,
                              "load_rate_at_least_20k": report.load_rate >= 20_000}
    assert out["import_tool_rate"] == round(report.written / 5.0)
