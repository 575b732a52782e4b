"""Names of the graph: datasets, labels, relationship types, indexes (docs/kg.md, docs/architecture.md)."""

from __future__ import annotations

import hashlib
from enum import StrEnum


class Dataset(StrEnum):
    ALFRED = "alfred"
    R2R = "r2r"
    REVERIE = "reverie"


# Per-dataset labels let each dataset have its own vector index: Neo4j 5.26 cannot pre-filter a
# vector search, so 'separate' retrieval (the paper's planS) queries the dataset's own index.
_LABEL_STEM = {Dataset.ALFRED: "Alfred", Dataset.R2R: "R2R", Dataset.REVERIE: "Reverie"}


def event_label(dataset: Dataset | str) -> str:
    return f"{_LABEL_STEM[Dataset(dataset)]}Event"


def task_label(dataset: Dataset | str) -> str:
    return f"{_LABEL_STEM[Dataset(dataset)]}Task"


EVENT_INDEX = "event_embedding"
TASK_INDEX = "task_embedding"


def event_index(dataset: Dataset | str | None = None) -> str:
    return EVENT_INDEX if dataset is None else f"{Dataset(dataset).value}_event_embedding"


def task_index(dataset: Dataset | str | None = None) -> str:
    return TASK_INDEX if dataset is None else f"{Dataset(dataset).value}_task_embedding"


def vector_index_names() -> list[str]:
    names = [EVENT_INDEX, TASK_INDEX]
    for d in Dataset:
        names += [event_index(d), task_index(d)]
    return names


def _digest(text: str) -> str:
    return hashlib.sha1(text.encode("utf-8")).hexdigest()[:16]


def event_uid(dataset: Dataset | str, normalised_text: str) -> str:
    """Events are deduplicated per dataset on normalised text, so the uid derives from both."""
    return f"{Dataset(dataset).value}:e:{_digest(normalised_text)}"


def concept_uid(dataset: Dataset | str, key: str) -> str:
    return f"{Dataset(dataset).value}:c:{key}"


def task_uid(dataset: Dataset | str, split: str, source_id: str) -> str:
    return f"{Dataset(dataset).value}:{split}:{source_id}"


#: ENDS_NEAR kept per event or concept, the most frequent object classes first: the largest REVERIE
#: concepts end at a few hundred distinct names, and the tail is noise for a subtask's end.
ENDS_KEPT = 16
#: Durations (`duration_counts`) are counted per number of actions up to this one; the last bucket
#: holds this and longer.
DURATION_CAP = 40
