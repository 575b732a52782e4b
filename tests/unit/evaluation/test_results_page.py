"""docs/results.md is generated: it must be exactly what docs/results/runs.toml and its runs give."""

from __future__ import annotations

from cli.report import DEFAULT_MANIFEST, DEFAULT_PAGE
from evaluation.results_report import REGENERATE, build


def test_the_committed_results_page_is_what_its_manifest_gives() -> None:
    committed = DEFAULT_PAGE.read_text(encoding="utf-8")
    assert committed == build(DEFAULT_MANIFEST, DEFAULT_PAGE), f"docs/results.md is stale: run `{REGENERATE}`"
