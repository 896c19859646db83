"""Training batches of MTGC-DT: episodes packed into rows of ``MAX_STEPS`` macro steps.

Keys of a batch (B rows, W steps each): ``states`` (B, W, STATE_DIM) float32, ``actions`` (B, W)
int64, ``mask`` (B, W) bool (True on real steps), ``rtg`` and ``detour`` (B, W) float32,
``timesteps`` (B, W) int64 (the step within its episode), and, packed only, ``segments`` (B, W)
int64 (which episode of its row a step belongs to).
"""

from __future__ import annotations

import numpy as np
import torch

from policies.data.sequences import Sequences, pack_rows

MAX_STEPS = 32
"""Timestep-embedding length: above every task's macro-step limit (16, 20)."""



def make_batch(seq: Sequences, idx: np.ndarray, device: torch.device, pack: bool = True,
               capacity: int = MAX_STEPS) -> dict[str, torch.Tensor]:
    """The episodes ``idx`` as model inputs: packed into rows of ``capacity`` (``MAX_STEPS``) steps
    (``segments`` says which episode of its row a step belongs to), or one right-padded
    episode per row (``pack=False``)."""
    lengths = seq.mask[idx].sum(1)
    rows = pack_rows(lengths, capacity) if pack else [[i] for i in range(len(idx))]
    width = max(sum(int(lengths[i]) for i in row) for row in rows)
    out = {
        "states": np.zeros((len(rows), width, seq.states.shape[2]), np.float32),
        "actions": np.zeros((len(rows), width), np.int64), "mask": np.zeros((len(rows), width), bool),
        "rtg": np.zeros((len(rows), width), np.float32), "detour": np.zeros((len(rows), width), np.float32),
        "timesteps": np.zeros((len(rows), width), np.int64), "segments": np.zeros((len(rows), width), np.int64),
    }
    for r, row in enumerate(rows):
        at = 0
        for segment, i in enumerate(row):
            e, n = idx[i], int(lengths[i])
            where = slice(at, at + n)
            out["states"][r, where] = seq.states[e, :n]
            for key in ("actions", "mask", "rtg", "detour"):
                out[key][r, where] = getattr(seq, key)[e, :n]
            out["timesteps"][r, where] = np.arange(n)
            out["segments"][r, where] = segment
            at += n
    batch = {k: torch.as_tensor(v, device=device) for k, v in out.items()}
    if not pack:
        del batch["segments"]  # one episode per row: the fused causal kernel applies
    return batch
