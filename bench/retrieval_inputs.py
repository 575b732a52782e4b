"""The retrieval benchmark's inputs: its options, the event matrix read from the graph (the exact
search's truth) and the deterministic query sample (held-out subtasks; novel texts, plus a share of
exact event texts, `--exact-share`, half by default)."""

from __future__ import annotations

import random
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import LiteralString

import neo4j
import numpy as np

from kg_schema.graph import Dataset
from kg_schema.paths import DEFAULT_DATA_DIR

# Every event with an embedding, for the exact search and to tell exact event texts from others.
ALL_EVENT_EMBEDDINGS: LiteralString = (
    "MATCH (e:Event) WHERE e.embedding IS NOT NULL RETURN e.uid AS uid, e.text AS text, e.embedding AS embedding"
)

@dataclass(frozen=True)
class RetrievalBenchOptions:
    url: str | None = None                  # a running service; default: start one
    data_dir: Path = DEFAULT_DATA_DIR
    split: str = "valid_seen"               # held-out split the queries come from (each reader takes
    datasets: tuple[Dataset, ...] = tuple(Dataset)  # either spelling, valid_* or val_*)
    queries: int = 400                      # measured query texts (`exact_share` of them exact event texts)
    exact_share: float = 0.5                # share of exact event texts in the measured mix (0: novel only)
    peer_embedder: str = "service"          # service (the service's encoder), torch, or both (two peer runs)
    k: int = 5
    successors: int = 5
    warmup: int = 200                       # untimed requests first (other texts than the measured ones)
    concurrency: tuple[int, ...] = (1, 8, 32)
    requests: int = 3000                    # most requests per throughput level
    duration_s: float = 10.0                # most seconds per throughput level
    workers: int = 1                        # uvicorn workers of the started service
    peer: bool = True
    keep_cache: bool = False                # the started service keeps its query-embedding LRU cache
    seed: int = 0
    service_env: dict[str, str] = field(default_factory=dict)  # extra EVENTKG_* for the started service


@dataclass
class QuerySet:
    texts: list[str]                        # measured, in order
    exact: list[bool]                       # texts[i] is an event's text
    warmup: list[str]
    sources: dict[str, int]

    def novel_texts(self) -> list[str]:
        """The measured texts that are no event's text (the model runs for each)."""
        return [t for t, e in zip(self.texts, self.exact, strict=True) if not e]

    @property
    def mixed(self) -> bool:
        """Both kinds are measured (so the mix is a row of its own)."""
        return any(self.exact) and not all(self.exact)


@dataclass
class EventMatrix:
    uids: list[str]
    texts: dict[str, int]                   # an event's text -> its first row
    vectors: np.ndarray                     # (n, d) float32, rows normalised

    def as_stored(self, texts: list[str], exact: list[bool], vectors: np.ndarray) -> np.ndarray:
        """`vectors` with each exact event text's row replaced by that event's stored embedding: the
        query the service searches with (its stored-embedding shortcut), so the recall truth for it.
        The two differ when the graph was embedded another way (bfloat16 ingest, float32 queries)."""
        out = vectors.copy()
        for i, (text, is_event) in enumerate(zip(texts, exact, strict=True)):
            if is_event:
                out[i] = self.vectors[self.texts[text]]
        return out

    def top_k(self, query_vectors: np.ndarray, k: int, chunk: int = 32) -> tuple[np.ndarray, np.ndarray]:
        """Indices (by descending cosine) and the k-th best cosine, per query row; `chunk` queries
        at a time (a grown graph's score matrix for every query at once would not fit)."""
        k = min(k, len(self.vectors))
        idx = np.empty((len(query_vectors), k), dtype=np.int64)
        kth = np.empty(len(query_vectors), dtype=np.float32)
        for start in range(0, len(query_vectors), chunk):
            scores = query_vectors[start:start + chunk] @ self.vectors.T
            part = np.argpartition(-scores, k - 1, axis=1)[:, :k]
            order = np.argsort(-np.take_along_axis(scores, part, axis=1), axis=1)
            top = np.take_along_axis(part, order, axis=1)
            idx[start:start + len(top)] = top
            kth[start:start + len(top)] = np.take_along_axis(scores, top[:, -1:], axis=1)[:, 0]
        return idx, kth


def read_event_matrix(driver: neo4j.Driver, database: str) -> EventMatrix:
    uids: list[str] = []
    texts: dict[str, int] = {}
    rows: list[np.ndarray] = []
    with driver.session(database=database, default_access_mode=neo4j.READ_ACCESS, fetch_size=5000) as session:
        for record in session.run(ALL_EVENT_EMBEDDINGS):
            uids.append(record["uid"])
            texts.setdefault(record["text"], len(uids) - 1)
            rows.append(np.asarray(record["embedding"], dtype=np.float32))
    if not rows:
        raise RuntimeError("the graph has no event with an embedding: load one first (`eventkg ingest`)")
    vectors = np.vstack(rows)
    vectors /= np.maximum(np.linalg.norm(vectors, axis=1, keepdims=True), 1e-12)
    return EventMatrix(uids, texts, vectors)


def held_out_texts(data_dir: Path, split: str, datasets: Iterable[Dataset]) -> dict[Dataset, list[str]]:
    """Distinct subtask texts per dataset, sorted (the sample below shuffles them with a seed)."""
    from services.ingest.readers import read_dataset

    out: dict[Dataset, list[str]] = {}
    for dataset in datasets:
        records, _ = read_dataset(dataset, data_dir, split)
        texts = {s.text.strip() for r in records for s in r.subtasks if s.text.strip()}
        out[dataset] = sorted(texts)
    return out


def _interleave(groups: Sequence[Sequence[str]]) -> list[str]:
    out: list[str] = []
    for i in range(max((len(g) for g in groups), default=0)):
        out += [g[i] for g in groups if i < len(g)]
    return out


def build_queries(held_out: dict[Dataset, list[str]], events: EventMatrix, n: int, warmup: int,
                  seed: int, exact_share: float = 0.5) -> QuerySet:
    """n measured texts, `exact_share` of them exact event texts (interleaved with the novel ones),
    and `warmup` more in the same proportion."""
    if not 0.0 <= exact_share <= 1.0:
        raise ValueError(f"exact_share must be in [0, 1], got {exact_share}")
    rng = random.Random(seed)
    novel_groups, exact_groups = [], []
    for dataset in sorted(held_out):
        shuffled = list(held_out[dataset])
        rng.shuffle(shuffled)
        novel_groups.append([t for t in shuffled if t not in events.texts])
        exact_groups.append([t for t in shuffled if t in events.texts])
    novel = _interleave(novel_groups)
    novel_set = set(novel)
    held_exact = _interleave(exact_groups)
    n_exact, w_exact = round(n * exact_share), round(warmup * exact_share)
    n_novel, w_novel = n - n_exact, warmup - w_exact
    need_exact = n_exact + w_exact
    exact = held_exact[:need_exact]
    if len(exact) < need_exact:  # fill with a sample of the graph's own event texts
        taken = set(exact)
        pool = sorted(events.texts.keys() - taken)
        exact += rng.sample(pool, min(len(pool), need_exact - len(exact)))
    if len(novel) < n_novel + w_novel:
        # A small or unusual split: event texts behind a leading filler ("then ...") are still
        # realistic subtasks but no event's text.
        pool = sorted(events.texts)
        rng.shuffle(pool)
        for text in pool:
            if len(novel) >= n_novel + w_novel:
                break
            candidate = _perturb(text, rng)
            if candidate not in events.texts and candidate not in novel_set:
                novel.append(candidate)
                novel_set.add(candidate)
    measured_exact, measured_novel = exact[:n_exact], novel[:n_novel]
    texts: list[str] = []
    flags: list[bool] = []
    taken_exact = 0
    for i, text in enumerate(measured_novel):  # spread the exact texts evenly among the novel ones
        texts.append(text)
        flags.append(False)
        while taken_exact < len(measured_exact) and taken_exact * len(measured_novel) < (i + 1) * len(measured_exact):
            texts.append(measured_exact[taken_exact])
            flags.append(True)
            taken_exact += 1
    texts += measured_exact[taken_exact:]
    flags += [True] * (len(measured_exact) - taken_exact)
    warm = _interleave([novel[n_novel:n_novel + w_novel], exact[n_exact:n_exact + w_exact]])
    held = set(held_exact)
    from_held = sum(1 for t in measured_exact if t in held)
    sources = {"novel_held_out": sum(1 for t in measured_novel if not _is_perturbed(t)),
               "novel_perturbed_event": sum(1 for t in measured_novel if _is_perturbed(t)),
               "exact_held_out": from_held, "exact_event_sample": len(measured_exact) - from_held}
    return QuerySet(texts, flags, warm, sources)


_FILLERS = ("then ", "now ", "next, ", "after that, ")


def _perturb(text: str, rng: random.Random) -> str:
    return rng.choice(_FILLERS) + text


def _is_perturbed(text: str) -> bool:
    # Only for the report's counts; a held-out text may start so too, which is harmless there.
    return text.startswith(_FILLERS)
