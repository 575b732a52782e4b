"""Embedding with the model's transformer run by ONNX Runtime (`EVENTKG_EMBEDDING_BACKEND=onnx`), for
the service's queries and ingest's texts alike (`kg_schema.embedding.make_encoder`).

For one short query PyTorch's per-operator overhead dominates: ONNX Runtime runs the same network
about 2.5x faster on these CPUs (one thread: ~4 ms instead of ~11 ms for an ALFRED sentence), with
the same vectors (within 1e-6). Only the sentence-transformers model's first module (the transformer)
is exported; tokenisation and every later module (pooling, normalisation, ...) are the model's own,
so any sentence-transformers model with a transformer first works, whatever its pooling.

The export is made once from the local weights (no hub) into the cache folder, keyed by the model's
folder and the library versions, and reused by every later start. Needs the optional packages
`onnxruntime` and `onnx` (project dependencies; without them the service falls back to torch).
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import logging
import os
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from kg_schema.embedding import load_model, model_dimension, resolve_model_path
from kg_schema.errors import ConfigError

log = logging.getLogger(__name__)

_INPUTS = ("input_ids", "attention_mask", "token_type_ids")


def _version(package: str) -> str:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return "-"


def export_path(name: str, cache_dir: Path) -> Path:
    key = "|".join([str(Path(resolve_model_path(name)).resolve()), _version("torch"), _version("transformers"),
                    _version("sentence-transformers")])
    return cache_dir / f"{hashlib.sha1(key.encode()).hexdigest()[:16]}.onnx"


class OnnxEncoder:
    """texts -> normalised float32 vectors, like kg_schema.embedding.embed, transformer on ONNX Runtime."""

    def __init__(self, name: str, cache_dir: Path, threads: int = 1, batch_size: int = 8,
                 device: str = "cpu", spin: bool = True) -> None:
        try:
            import onnxruntime as ort
        except ImportError as exc:
            raise ConfigError("EVENTKG_EMBEDDING_BACKEND=onnx needs the package onnxruntime (and onnx to "
                              "export the model once): pip install onnxruntime onnx") from exc
        import torch

        self._torch = torch
        self.model = load_model(name, device)
        self.dimension = model_dimension(name, device)
        self.batch_size = batch_size
        self._modules = list(self.model)
        # sentence-transformers 5+ names it preprocess; 3.x, tokenize.
        self._preprocess = getattr(self.model, "preprocess", None) or self.model.tokenize
        path = export_path(name, cache_dir)
        if not path.exists():
            self._export(path)
        options = ort.SessionOptions()
        if threads > 0:
            options.intra_op_num_threads = threads
            options.inter_op_num_threads = 1
        # Spinning pool threads answer a lone call sooner on idle cores, and steal them from Neo4j and
        # the other processes on busy ones.
        options.add_session_config_entry("session.intra_op.allow_spinning", "1" if spin else "0")
        self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        self._inputs = [i.name for i in self.session.get_inputs()]
        self._mean_normalize = _is_mean_normalize(self._modules[1:])

    def _features(self, texts: list[str]) -> dict[str, Any]:
        return dict(self._preprocess(texts))

    def _export(self, path: Path) -> None:
        import torch

        transformer: Any = self._modules[0].auto_model
        transformer.eval()
        sample = self._features(["pick up the apple"])
        names = [n for n in _INPUTS if n in sample]

        class Network(torch.nn.Module):
            def __init__(self) -> None:
                super().__init__()
                self.inner = transformer

            def forward(self, *tensors: Any) -> Any:
                return self.inner(**dict(zip(names, tensors, strict=True))).last_hidden_state

        axes = {n: {0: "batch", 1: "tokens"} for n in [*names, "token_embeddings"]}
        path.parent.mkdir(parents=True, exist_ok=True)
        log.info("exporting the embedding model's transformer to %s (once)", path)
        # Written beside, then renamed: a concurrent start (another worker) never reads half a file.
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".onnx.tmp")
        os.close(fd)
        try:
            with torch.inference_mode(False), torch.no_grad(), warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the exporter's notes on traced control flow
                torch.onnx.export(Network(), tuple(sample[n] for n in names), tmp, input_names=names,
                                  output_names=["token_embeddings"], dynamic_axes=axes, opset_version=17,
                                  dynamo=False)
            os.chmod(tmp, 0o644)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)

    def _encode_chunk(self, texts: list[str]) -> np.ndarray:
        torch = self._torch
        features = self._features(texts)
        feeds = {n: features[n].numpy().astype(np.int64) for n in self._inputs}
        (tokens,) = self.session.run(["token_embeddings"], feeds)
        if self._mean_normalize:
            return _mean_normalize(tokens, feeds["attention_mask"])
        features["token_embeddings"] = torch.from_numpy(tokens)
        with torch.inference_mode():
            for module in self._modules[1:]:
                features = module(features)
            vectors = torch.nn.functional.normalize(features["sentence_embedding"], dim=1)
        return vectors.numpy().astype(np.float32)

    def __call__(self, texts: list[str]) -> np.ndarray:
        if not texts:
            return np.zeros((0, self.dimension), dtype=np.float32)
        # Length-sorted passes of batch_size, as sentence-transformers does: little padding.
        order = sorted(range(len(texts)), key=lambda i: -len(texts[i]))
        out = np.empty((len(texts), self.dimension), dtype=np.float32)
        for start in range(0, len(order), self.batch_size):
            chunk = order[start:start + self.batch_size]
            out[chunk] = self._encode_chunk([texts[i] for i in chunk])
        return out


def _is_mean_normalize(modules: list[Any]) -> bool:
    """The usual head (all-MiniLM-L6-v2's): mean pooling over the tokens, then L2 normalisation."""
    if len(modules) != 2 or type(modules[0]).__name__ != "Pooling" or type(modules[1]).__name__ != "Normalize":
        return False
    pooling = modules[0]
    return getattr(pooling, "pooling_mode", None) == "mean" and getattr(pooling, "include_prompt", True) is True


def _mean_normalize(tokens: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """That head in numpy: for one short query, torch's per-operator cost (~0.5 ms, 1 ms and more on
    busy cores) was a tenth of the model call (docs/benchmarks.md, "One client"); same vectors within 1e-6."""
    weights = mask[:, :, None].astype(np.float32)
    pooled = (tokens * weights).sum(axis=1) / np.maximum(weights.sum(axis=1), 1e-9)
    return (pooled / np.maximum(np.linalg.norm(pooled, axis=1, keepdims=True), 1e-12)).astype(np.float32)
