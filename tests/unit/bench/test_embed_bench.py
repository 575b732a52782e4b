import numpy as np

from bench.embed import top_k_overlap


def _unit(rows: np.ndarray) -> np.ndarray:
    return rows / np.linalg.norm(rows, axis=1, keepdims=True)


def test_the_same_vectors_overlap_fully_and_too_few_rows_give_none():
    vectors = _unit(np.random.default_rng(0).normal(size=(60, 8)))
    assert top_k_overlap(vectors, vectors, queries=10) == 1.0
    assert top_k_overlap(vectors[:14], vectors[:14], queries=10) is None


def test_a_corpus_that_moved_loses_exactly_the_neighbours_it_moved():
    rng = np.random.default_rng(1)
    reference = _unit(rng.normal(size=(41, 8)))
    query = reference[:1]
    corpus = reference[1:]
    top = np.argsort(-(query @ corpus.T)[0])[:5]
    other = reference.copy()
    other[1 + top[0]] = -query[0]  # the best neighbour now points away from the query
    assert top_k_overlap(reference, other, queries=1) == 0.8


def test_the_bench_compares_float32_onnx_with_bf16_on_real_texts():
    from bench.embed import EmbedBenchOptions, run_embed_bench
    from kg_schema.graph import Dataset
    from tests.conftest import DATA_DIR

    result = run_embed_bench(EmbedBenchOptions(DATA_DIR, (Dataset.R2R,), "val_seen", texts=40,
                                               backends=("onnx", "bf16"), rounds=1, queries=10))
    assert result["texts"] == 40 and set(result["texts_per_s"]) == {"onnx", "bf16"}
    assert result["top5_overlap_vs_onnx"]["onnx"] == 1.0
    # bfloat16 moves the vectors a little, and rarely a neighbour
    assert 0.999 < result["min_cosine_vs_onnx"]["bf16"] < 1.0
    assert result["top5_overlap_vs_onnx"]["bf16"] >= 0.8
