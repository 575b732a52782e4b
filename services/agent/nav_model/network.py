"""The network: a context vector from the texts and the history, a vector per candidate (and one
learned STOP candidate), and per candidate three outputs: the action logit, S (the subtask is done
once this move is made) and R (the subtask is going to be completed, after this move).

Texts come in one of two kinds (`text.py`), one network for both:
- "tokens" (a learned vocabulary): word embeddings plus a position embedding; the context and every
  candidate attend over the words of the subtask and of the instruction (where in the instruction
  the agent is, which words name this candidate's objects); object-name sets are the mean of their
  word embeddings;
- "vectors" (MiniLM sentence vectors): each text is one projected vector (a one-word "sentence" to
  attend over), each object-name set its mean vector, projected.

S and R are read at the candidate the agent chooses: the controller sees them after the move, as the
paper's model emits them with each action.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import nn

from services.agent.nav_model.features import GEOM, HISTORY, Packed, scalar_count
from services.agent.nav_model.text import MAX_TEXT_TOKENS, PAD


class TextEncoder(nn.Module):
    """Texts -> (per-word vectors [B, L, H], mask [B, L]); object-name sets -> [..., H]."""

    def __init__(self, kind: str, text_dim: int, hidden: int) -> None:
        super().__init__()
        self.kind = kind
        if kind == "tokens":
            self.words = nn.Embedding(text_dim, hidden, padding_idx=PAD)
            self.bag = nn.EmbeddingBag(text_dim, hidden, mode="mean", padding_idx=PAD)
            self.position = nn.Embedding(MAX_TEXT_TOKENS, hidden)
        elif kind == "vectors":
            self.text_proj = nn.Linear(text_dim, hidden)
            self.set_proj = nn.Linear(text_dim, hidden)
        else:
            raise ValueError(f"text kind must be tokens or vectors, got {kind!r}")

    def text(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.kind == "vectors":
            return self.text_proj(x).unsqueeze(1), torch.ones(x.shape[0], 1, dtype=torch.bool)
        ids = x.long()
        real = (ids != PAD).any(0).nonzero()
        ids = ids[:, :int(real[-1]) + 1 if len(real) else 1]   # cut the batch's common padding (the cost)
        mask = ids != PAD
        mask[:, 0] = True      # an empty text attends to its (padding) first slot, never to nothing
        pos = torch.arange(ids.shape[1]).unsqueeze(0)
        return self.words(ids) + self.position(pos), mask

    def sets(self, x: torch.Tensor) -> torch.Tensor:
        if self.kind == "vectors":
            return self.set_proj(x)
        shape = x.shape[:-1]
        flat = self.bag(x.long().reshape(-1, x.shape[-1]))     # an all-padding bag is the zero vector
        return flat.reshape(*shape, -1)


def attend(query: torch.Tensor, keys: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """query [B, Q, H] over keys [B, L, H] (mask [B, L]) -> [B, Q, H]."""
    scores = torch.einsum("bqh,blh->bql", query, keys) / math.sqrt(keys.shape[-1])
    scores = scores.masked_fill(~mask.unsqueeze(1), float("-inf"))
    return torch.einsum("bql,blh->bqh", torch.softmax(scores, dim=-1), keys)


class NavNet(nn.Module):
    def __init__(self, text_dim: int = 384, hidden: int = 128, kind: str = "vectors", graph: bool = False) -> None:
        """`graph`: the inputs carry the graph features' context number (features.scalar_count)."""
        super().__init__()
        self.text_dim, self.hidden, self.kind = text_dim, hidden, kind
        h = hidden
        self.enc = TextEncoder(kind, text_dim, h)
        self.ctx = nn.Sequential(nn.Linear(4 * h + scalar_count(graph), h), nn.ReLU(), nn.Linear(h, h), nn.ReLU())
        self.ctx_query = nn.Linear(h, 2 * h)
        self.ctx_after = nn.Sequential(nn.Linear(3 * h, h), nn.ReLU())
        self.cand = nn.Sequential(nn.Linear(h + GEOM, h), nn.ReLU())
        self.cand_query = nn.Linear(h, h)
        self.stop = nn.Parameter(torch.zeros(h))
        self.joint = nn.Sequential(nn.Linear(4 * h, h), nn.ReLU(), nn.Linear(h, 3))

    def forward(self, sub: torch.Tensor, instr: torch.Tensor, around: torch.Tensor, hist: torch.Tensor,
                scalars: torch.Tensor, cand_vec: torch.Tensor, cand_geom: torch.Tensor,
                mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(action logits, S logits, R logits), each [B, C + 1]; slot C is STOP; padding is -inf in the first."""
        sub_w, sub_m = self.enc.text(sub)                                               # [B, Ls, H]
        ins_w, ins_m = self.enc.text(instr)
        pooled = [(w * m.unsqueeze(-1)).sum(1) / m.sum(1, keepdim=True) for w, m in ((sub_w, sub_m), (ins_w, ins_m))]
        hist_v = self.enc.sets(hist)                                                    # [B, HISTORY, H]
        present = (hist != 0).any(-1).unsqueeze(-1)                                     # [B, HISTORY, 1]
        hist_v = (hist_v * present).sum(1) / present.sum(1).clamp(min=1)
        ctx = self.ctx(torch.cat([*pooled, self.enc.sets(around), hist_v, scalars], dim=-1))
        q_sub, q_ins = self.ctx_query(ctx).unsqueeze(1).chunk(2, dim=-1)
        ctx = self.ctx_after(torch.cat([ctx, attend(q_sub, sub_w, sub_m).squeeze(1),
                                        attend(q_ins, ins_w, ins_m).squeeze(1)], dim=-1))  # [B, H]
        cand = self.cand(torch.cat([self.enc.sets(cand_vec), cand_geom], dim=-1))        # [B, C, H]
        stop = self.stop.expand(cand.shape[0], 1, -1)
        every = torch.cat([cand, stop], dim=1)                                          # [B, C+1, H]
        read = attend(self.cand_query(every), sub_w, sub_m)                             # the words about it
        ctx_b = ctx.unsqueeze(1).expand_as(every)
        out = self.joint(torch.cat([every, ctx_b, every * ctx_b, every * read], dim=-1))  # [B, C+1, 3]
        full_mask = torch.cat([mask, torch.ones_like(mask[:, :1])], dim=1)
        logits = out[..., 0].masked_fill(~full_mask, float("-inf"))
        return logits, out[..., 1], out[..., 2]


def tensors(packed: Packed, idx: np.ndarray, texts: np.ndarray, sets: np.ndarray) -> dict[str, Any]:
    """The network's inputs for rows `idx` of `packed`, gathered from the tables (vectors or word ids)."""
    hist_ids = packed.hist[idx]
    assert hist_ids.shape[1] == HISTORY
    return {
        "sub": torch.from_numpy(texts[packed.sub[idx]]),
        "instr": torch.from_numpy(texts[packed.instr[idx]]),
        "around": torch.from_numpy(sets[packed.around[idx]]),
        "hist": torch.from_numpy(sets[hist_ids]),
        "scalars": torch.from_numpy(packed.scalars[idx]),
        "cand_vec": torch.from_numpy(sets[packed.cands[idx]]),
        "cand_geom": torch.from_numpy(packed.geom[idx].astype(np.float32)),
        "mask": torch.from_numpy(packed.mask[idx]),
    }


def outputs(net: Any, packed: Packed, idx: np.ndarray, texts: np.ndarray, sets: np.ndarray,
            batch: int = 1024) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(action probabilities, S, R) per row of `idx` and slot, in forward passes of `batch` rows:
    the one place the agent, the training's evaluation and its rollouts read the network."""
    parts: list[list[np.ndarray]] = [[], [], []]
    with torch.no_grad():
        for k in range(0, len(idx), batch):
            logits, s, r = net(**tensors(packed, idx[k:k + batch], texts, sets))
            for out, value in zip(parts, (torch.softmax(logits, dim=-1), torch.sigmoid(s), torch.sigmoid(r)),
                                  strict=True):
                out.append(value.numpy())
    return tuple(np.concatenate(p) for p in parts)  # type: ignore[return-value]


def parameter_count(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())


__all__ = ["NavNet", "parameter_count", "tensors"]
