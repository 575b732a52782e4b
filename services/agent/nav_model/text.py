"""Sentence vectors of subtasks, instructions and object names: the offline all-MiniLM-L6-v2 the graph
uses (`kg_schema.embedding`), computed once per text and cached on disk under `.cache/nav_model/`."""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from kg_schema.paths import CACHE_DIR

DEFAULT_CACHE = CACHE_DIR / "nav_model"


class TextVectors:
    """text -> unit vector (float32). `ensure(texts)` embeds the missing ones in one batch."""

    def __init__(self, model: str, dim: int | None = None, cache_dir: Path | None = DEFAULT_CACHE,
                 device: str = "cpu") -> None:
        self.model = model
        self.device = device
        self._vectors: dict[str, np.ndarray] = {}
        self._dim = dim
        self._file = None
        if cache_dir is not None:
            tag = hashlib.sha1(model.encode()).hexdigest()[:10]
            self._file = Path(cache_dir) / f"text-{tag}.npz"
            self._load()
        self._dirty = False

    @property
    def dim(self) -> int:
        if self._dim is None:
            from kg_schema.embedding import model_dimension

            self._dim = model_dimension(self.model, self.device)
        return self._dim

    def _load(self) -> None:
        if self._file is None or not self._file.is_file():
            return
        data = np.load(self._file, allow_pickle=False)
        texts, vectors = data["texts"], data["vectors"]
        if self._dim is not None and vectors.shape[1] != self._dim:
            return  # another model's cache under a clashing name: ignore it
        self._dim = int(vectors.shape[1])
        self._vectors = {str(t): v for t, v in zip(texts, vectors, strict=True)}

    def save(self) -> None:
        if self._file is None or not self._dirty or not self._vectors:
            return
        self._file.parent.mkdir(parents=True, exist_ok=True)
        mine = self._vectors
        self._vectors = {}
        self._load()  # another process may have added texts since: keep them (the union is written)
        self._vectors.update(mine)
        texts = list(self._vectors)
        tmp = self._file.with_suffix(".tmp.npz")
        np.savez(tmp, texts=np.array(texts), vectors=np.stack([self._vectors[t] for t in texts]))
        tmp.replace(self._file)
        self._dirty = False

    def ensure(self, texts: Iterable[str], batch_size: int = 128) -> None:
        missing = sorted({t for t in texts if t not in self._vectors})
        if not missing:
            return
        from kg_schema.embedding import embed

        vectors = embed(missing, self.model, self.device, batch_size=batch_size)
        if self._dim is None:
            self._dim = int(vectors.shape[1])
        for t, v in zip(missing, vectors, strict=True):
            self._vectors[t] = v.astype(np.float32)
        self._dirty = True

    def __call__(self, text: str) -> np.ndarray:
        found = self._vectors.get(text)
        if found is None:
            self.ensure([text])
            found = self._vectors[text]
        return found

    def __len__(self) -> int:
        return len(self._vectors)
