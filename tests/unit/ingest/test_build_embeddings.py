"""A build embeds each distinct text once, across datasets and kinds (events, tasks)."""

from __future__ import annotations

import numpy as np
import pytest

from kg_schema.settings import EmbeddingConfig
from services.ingest import pipeline
from services.ingest.progress import QUIET


def test_a_text_seen_earlier_in_the_build_is_not_embedded_again(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[list[str]] = []

    def encode(texts: list[str]) -> np.ndarray:
        calls.append(list(texts))
        return np.array([[float(len(t)), 1.0] for t in texts], dtype=np.float32)

    monkeypatch.setattr(pipeline, "_encoder", lambda *_: encode)
    embed = pipeline.BuildEmbeddings(EmbeddingConfig(_env_file=None), QUIET, dimension=2)  # type: ignore[call-arg]
    events = embed(["go left", "go", "go left"], "r2r: embed events")
    tasks = embed(["go", "walk to the sofa"], "reverie: embed tasks")
    assert sorted(t for call in calls for t in call) == ["go", "go left", "walk to the sofa"]
    np.testing.assert_array_equal(events[:, 0], [7, 2, 7])
    np.testing.assert_array_equal(tasks[:, 0], [2, 16])
    assert embed([], "nothing").shape == (0, 2)
    assert embed.encoded == 3, "the distinct texts the model ran for, as the build report counts them"
