"""`eventkg bench embed`: ingest's embedding phase alone, backend against backend, in one run.

The same sample of train texts (subtasks and coarse instructions, as ingest embeds them) goes through
each backend's encoder the way ingest calls it (`kg_schema.embedding.make_encoder` with every core,
`encode_all` length-sorted in chunks), the backends alternating for `rounds` rounds so that a shared
machine's load falls on each alike. Reports texts/s per round and the largest difference between
the backends' vectors (they must agree within float tolerance). With `batch_sizes`, each backend at
each of them (texts per forward pass, `EVENTKG_EMBEDDING_BATCH_SIZE`), keyed `backend@size`.

Backend `bf16` is torch under bfloat16 autocast (`EVENTKG_EMBEDDING_PRECISION=bfloat16`), whose vectors
differ a little. What that difference does to retrieval is `top5_overlap_vs_<reference>`: the first
`queries` texts, embedded by the reference, search the rest as embedded by each backend (exact
search), and the share of the reference's own top 5 found again is reported; that is what a graph
built with that backend answers the service's float32 queries.
"""

from __future__ import annotations

import os
import random
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kg_schema.embedding import encode_all, make_encoder
from kg_schema.graph import Dataset
from kg_schema.settings import EmbeddingConfig


@dataclass(frozen=True)
class EmbedBenchOptions:
    data_dir: Path
    datasets: tuple[Dataset, ...] = tuple(Dataset)
    split: str = "train"
    texts: int = 4000
    backends: tuple[str, ...] = ("torch", "onnx")
    rounds: int = 2
    seed: int = 0
    batch_sizes: tuple[int, ...] = ()  # () : the configured EVENTKG_EMBEDDING_BATCH_SIZE only
    queries: int = 500  # of the sampled texts, searched against the others for the top-5 overlap


# backend name -> (what runs the model, precision)
BACKENDS = {"torch": ("torch", "float32"), "onnx": ("onnx", "float32"), "bf16": ("torch", "bfloat16")}


def sample_texts(opts: EmbedBenchOptions) -> list[str]:
    from services.ingest.readers import read_dataset

    texts: set[str] = set()
    for dataset in opts.datasets:
        records, _ = read_dataset(dataset, opts.data_dir, opts.split)
        for record in records:
            texts.add(record.text)
            texts.update(s.text for s in record.subtasks)
    pool = sorted(t for t in texts if t.strip())
    return random.Random(opts.seed).sample(pool, min(opts.texts, len(pool)))


def run_embed_bench(opts: EmbedBenchOptions) -> dict[str, Any]:
    emb = EmbeddingConfig()
    texts = sample_texts(opts)
    sizes = opts.batch_sizes or (emb.embedding_batch_size,)
    variants = {(f"{b}@{n}" if opts.batch_sizes else b): (b, n) for b in opts.backends for n in sizes}
    encoders = {name: make_encoder(emb.embedding_model, emb.embedding_device, BACKENDS[backend][0], threads=0,
                                   batch_size=n, precision=BACKENDS[backend][1])
                for name, (backend, n) in variants.items()}
    rates: dict[str, list[float]] = {name: [] for name in variants}
    vectors: dict[str, np.ndarray] = {}
    loads: list[list[float]] = []
    for _ in range(opts.rounds):
        for backend, encode in encoders.items():
            loads.append([round(x, 2) for x in os.getloadavg()])
            t0 = time.perf_counter()
            vectors[backend] = encode_all(encode, texts)
            rates[backend].append(round(len(texts) / (time.perf_counter() - t0), 1))
    reference = next(iter(variants))
    first = vectors[reference]
    return {
        "texts": len(texts), "model": emb.embedding_model, "batch_size": list(sizes) if opts.batch_sizes
        else emb.embedding_batch_size,
        "rounds": opts.rounds, "cpu_count": os.cpu_count(), "load_average_1min": [x[0] for x in loads],
        "texts_per_s": rates,
        "max_abs_diff_vs_" + reference: {b: float(np.abs(v - first).max()) for b, v in vectors.items()},
        "min_cosine_vs_" + reference: {b: float((v * first).sum(axis=1).min()) for b, v in vectors.items()},
        "top5_overlap_vs_" + reference: {b: top_k_overlap(first, v, opts.queries) for b, v in vectors.items()},
    }


def top_k_overlap(reference: np.ndarray, other: np.ndarray, queries: int, k: int = 5) -> float | None:
    """Rows [:queries] of `reference` as queries, rows [queries:] as the corpus: the share of each
    query's exact top k over the reference corpus that is also in its top k over `other`'s corpus."""
    if len(reference) <= queries + k or queries < 1:
        return None
    q = reference[:queries]
    want = np.argsort(-(q @ reference[queries:].T), axis=1)[:, :k]
    got = np.argsort(-(q @ other[queries:].T), axis=1)[:, :k]
    return round(float(np.mean([len(set(a) & set(b)) / k for a, b in zip(want, got, strict=True)])), 4)
