"""The network: a context vector from the texts and the history, a vector per candidate (and one
learned STOP candidate), and per candidate three outputs: the action logit, S (the subtask is done
once this move is made) and R (the subtask is going to be completed, after this move).

S and R are read at the candidate the agent chooses: the controller sees them after the move, as the
paper's model emits them with each action. About 0.8 M parameters with MiniLM's 384 dimensions.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from services.agent.nav_model.features import GEOM, HISTORY, MAX_CANDIDATES, SCALARS, Packed


class NavNet(nn.Module):
    def __init__(self, text_dim: int = 384, hidden: int = 256) -> None:
        super().__init__()
        self.text_dim, self.hidden = text_dim, hidden
        self.ctx = nn.Sequential(nn.Linear(4 * text_dim + SCALARS, hidden), nn.ReLU(),
                                 nn.Linear(hidden, hidden), nn.ReLU())
        self.cand = nn.Sequential(nn.Linear(text_dim + GEOM, hidden), nn.ReLU())
        self.stop = nn.Parameter(torch.zeros(hidden))
        self.joint = nn.Sequential(nn.Linear(3 * hidden, hidden), nn.ReLU(), nn.Linear(hidden, 3))

    def forward(self, sub: torch.Tensor, instr: torch.Tensor, around: torch.Tensor, hist: torch.Tensor,
                scalars: torch.Tensor, cand_vec: torch.Tensor, cand_geom: torch.Tensor,
                mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(action logits, S logits, R logits), each [B, C + 1]; slot C is STOP; padding is -inf in the first."""
        ctx = self.ctx(torch.cat([sub, instr, around, hist, scalars], dim=-1))           # [B, H]
        cand = self.cand(torch.cat([cand_vec, cand_geom], dim=-1))                      # [B, C, H]
        stop = self.stop.expand(cand.shape[0], 1, -1)
        every = torch.cat([cand, stop], dim=1)                                          # [B, C+1, H]
        ctx_b = ctx.unsqueeze(1).expand_as(every)
        out = self.joint(torch.cat([every, ctx_b, every * ctx_b], dim=-1))             # [B, C+1, 3]
        full_mask = torch.cat([mask, torch.ones_like(mask[:, :1])], dim=1)
        logits = out[..., 0].masked_fill(~full_mask, float("-inf"))
        return logits, out[..., 1], out[..., 2]


def tensors(packed: Packed, idx: np.ndarray, texts: np.ndarray, sets: np.ndarray) -> dict[str, Any]:
    """The network's inputs for rows `idx` of `packed`, vectors gathered from the tables."""
    hist_ids = packed.hist[idx]
    hist_vec = sets[hist_ids]                                   # [B, HISTORY, D]
    n_hist = np.maximum((hist_ids > 0).sum(axis=1, keepdims=True), 1)
    assert hist_ids.shape[1] == HISTORY
    return {
        "sub": torch.from_numpy(texts[packed.sub[idx]]),
        "instr": torch.from_numpy(texts[packed.instr[idx]]),
        "around": torch.from_numpy(sets[packed.around[idx]]),
        "hist": torch.from_numpy((hist_vec.sum(axis=1) / n_hist).astype(np.float32)),
        "scalars": torch.from_numpy(packed.scalars[idx]),
        "cand_vec": torch.from_numpy(sets[packed.cands[idx]]),
        "cand_geom": torch.from_numpy(packed.geom[idx].astype(np.float32)),
        "mask": torch.from_numpy(packed.mask[idx]),
    }


def parameter_count(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())


__all__ = ["MAX_CANDIDATES", "NavNet", "parameter_count", "tensors"]
