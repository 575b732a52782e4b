"""The text inputs of the action model, two kinds with one interface (`text_row`, `set_row`):
- `TextVectors`: sentence vectors of subtasks, instructions and object names, the offline
  all-MiniLM-L6-v2 the graph uses (`kg_schema.embedding`), computed once per text and cached on
  disk under `.cache/nav_model/`;
- `Vocabulary`: a learned vocabulary, texts as word ids (the network embeds them and attends over
  the words of the subtask and the instruction)."""

from __future__ import annotations

import hashlib
import re
from collections import Counter
from collections.abc import Iterable, Sequence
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

    # --- the rows the featurizer stores (the same interface as Vocabulary) ---

    kind = "vectors"

    def text_row(self, text: str) -> np.ndarray:
        return self(text)

    def set_row(self, names: Sequence[str]) -> np.ndarray:
        if not names:
            return np.zeros(self.dim, dtype=np.float32)
        return np.mean([self(n) for n in names], axis=0).astype(np.float32)

    def empty_set(self) -> np.ndarray:
        return np.zeros(self.dim, dtype=np.float32)


_TOKEN = re.compile(r"[a-z]+")
PAD, UNK = 0, 1
MAX_TEXT_TOKENS = 80      # R2R instructions: 29 words on average; the rare longer ones are cut
MAX_SET_TOKENS = 24       # distinct words of the object names in one direction


def tokens(text: str) -> list[str]:
    return _TOKEN.findall(text.lower())


class Vocabulary:
    """A learned vocabulary: text -> word ids (the network embeds them and attends over them).
    Built from the training texts and object names; words seen fewer than `min_count` times are UNK."""

    kind = "tokens"
    model = "vocab"

    def __init__(self, words: Sequence[str]) -> None:
        self.words = list(words)
        self.index = {w: i + 2 for i, w in enumerate(self.words)}

    @classmethod
    def build(cls, texts: Iterable[str], names: Iterable[str], min_count: int = 2) -> Vocabulary:
        counts: Counter[str] = Counter()
        for t in texts:
            counts.update(tokens(t))
        keep = {w for w, n in counts.items() if n >= min_count}
        for n in names:
            keep.update(tokens(n))     # every object word: the candidates are described by them
        return cls(sorted(keep))

    @property
    def size(self) -> int:
        return len(self.words) + 2

    @property
    def dim(self) -> int:
        return self.size   # what a checkpoint's text_dim records for a vocabulary

    def ids(self, words: Sequence[str], limit: int) -> np.ndarray:
        out = np.zeros(limit, dtype=np.int32)
        got = [self.index.get(w, UNK) for w in words][:limit]
        out[:len(got)] = got
        return out

    def text_row(self, text: str) -> np.ndarray:
        return self.ids(tokens(text), MAX_TEXT_TOKENS)

    def set_row(self, names: Sequence[str]) -> np.ndarray:
        seen: dict[str, None] = {}
        for n in names:
            for w in tokens(n):
                seen.setdefault(w)
        return self.ids(list(seen), MAX_SET_TOKENS)

    def empty_set(self) -> np.ndarray:
        return np.zeros(MAX_SET_TOKENS, dtype=np.int32)

    def ensure(self, texts: Iterable[str], batch_size: int = 128) -> None:
        """Nothing to compute ahead (the TextVectors interface)."""

    def save(self) -> None:
        """Nothing cached (the TextVectors interface)."""
