"""Checkpoints of the learned action model: the weights plus what they were trained with (format
version, the text input: a learned vocabulary or an embedding model and its dimension, the priors
of the features), checked on load so that a checkpoint of another version or another embedding fails
with a clear error, not a shape mismatch."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from kg_schema.errors import ConfigError

FORMAT = "eventkg-nav-action-model"
VERSION = 4   # 2: word attention, progress scalars, the learned vocabulary; 3: target / room / exploration features;
#             4: the target reader of v4 (participles, pronouns, vague heads, parts, synonyms: features differ)


class CheckpointError(ConfigError):
    """The checkpoint is missing, unreadable, or not one this code can run."""


def first_line(exc: BaseException, limit: int = 160) -> str:
    """An exception's first line, cut to `limit` characters: enough to name the problem on one line."""
    text = (str(exc).strip().splitlines() or [""])[0]
    return text if len(text) <= limit else text[:limit - 3] + "..."


@dataclass
class Checkpoint:
    state_dict: dict[str, Any]
    embedding_model: str
    text_dim: int
    hidden: int
    moves_per_clause: dict[str, float]
    windows: dict[str, int]
    card: dict[str, Any] = field(default_factory=dict)
    version: int = VERSION
    text_kind: str = "vectors"                      # "tokens": the learned vocabulary `vocab`
    vocab: list[str] = field(default_factory=list)
    graph_features: bool = False                    # reads the graph's expected end objects (planS / planF)

    def save(self, path: Path) -> None:
        import torch

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        torch.save({"format": FORMAT, "version": self.version, "embedding_model": self.embedding_model,
                    "text_dim": self.text_dim, "hidden": self.hidden, "moves_per_clause": self.moves_per_clause,
                    "windows": self.windows, "card": self.card, "state_dict": self.state_dict,
                    "text_kind": self.text_kind, "vocab": self.vocab, "graph_features": self.graph_features}, tmp)
        tmp.replace(path)


def load_checkpoint(path: Path, expect_dim: int | None = None) -> Checkpoint:
    """Read and check a checkpoint; `expect_dim` is the text embedding's dimension at run time."""
    import pickle
    import zipfile

    import torch

    path = Path(path)
    if path.is_dir():
        raise CheckpointError(f"{path} is a folder, not an action model checkpoint")
    if not path.is_file():
        raise CheckpointError(f"action model checkpoint {path} does not exist "
                              "(train one: eventkg train action-model --out PATH)")
    if not zipfile.is_zipfile(path):
        raise CheckpointError(f"{path} is not an action model checkpoint (not a torch checkpoint file); "
                              "write one with eventkg train action-model")
    try:
        raw = torch.load(path, map_location="cpu", weights_only=True)
    except (OSError, RuntimeError, EOFError, pickle.UnpicklingError, ValueError) as exc:
        # torch's own text runs to a page (and suggests weights_only=False, wrong for a stray file).
        raise CheckpointError(f"{path} is not a readable action model checkpoint ({type(exc).__name__}: "
                              f"{first_line(exc)}); write one with eventkg train action-model") from exc
    if not isinstance(raw, dict) or raw.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not an action model checkpoint (format {FORMAT!r})")
    if raw.get("version") != VERSION:
        raise CheckpointError(f"{path} is checkpoint version {raw.get('version')!r}; this build reads version "
                              f"{VERSION}: retrain it with eventkg train action-model")
    try:
        ckpt = Checkpoint(state_dict=raw["state_dict"], embedding_model=str(raw["embedding_model"]),
                          text_dim=int(raw["text_dim"]), hidden=int(raw["hidden"]),
                          moves_per_clause={str(k): float(v) for k, v in raw["moves_per_clause"].items()},
                          windows={str(k): int(v) for k, v in raw["windows"].items()},
                          card=dict(raw.get("card") or {}), version=int(raw["version"]),
                          text_kind=str(raw["text_kind"]), vocab=[str(w) for w in raw["vocab"]],
                          graph_features=bool(raw.get("graph_features", False)))
        if ckpt.text_kind not in ("tokens", "vectors"):
            raise ValueError(f"text_kind {ckpt.text_kind!r}")
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise CheckpointError(f"{path}: malformed action model checkpoint ({exc})") from exc
    if expect_dim is not None and ckpt.text_kind == "vectors" and expect_dim != ckpt.text_dim:
        raise CheckpointError(f"{path} was trained on {ckpt.text_dim}-dimensional text embeddings "
                              f"({ckpt.embedding_model}); the configured embedding gives {expect_dim}: "
                              "retrain it or configure its embedding model")
    return ckpt
