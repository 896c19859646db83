"""Training steps per second of the object-centric MTGC-DT on a rearrangement dataset, several
settings interleaved in one process (so each sees the same load), one thread.

    OMP_NUM_THREADS=1 python scripts/rearrange_step_rate.py runs/learn/rearrange_n3-6_2000.h5 [rounds]

The tiny model of docs/rearrange.md (width 32, 1 set layer, 2 time layers, 16 episodes a step);
each round runs 5 steps of every setting in turn; the first round is a warm-up. Prints the
median steps/s of each setting.
"""

import sys
import time

import numpy as np
import torch

from policies.data.batching import make_batch
from policies.methods.mtgc_dt import (
    TrainConfig,
    batch_capacity,
    build_model,
    loss_terms,
    make_optimizer,
    sequences_layout,
    training_sequences,
    training_set_tokens,
)

BASE = dict(architecture="objects", embed_dim=32, set_layers=1, layers=2, heads=2, batch_size=16, lr=2e-3,
            warmup_steps=20, seed=0)
SETTINGS = {
    "as before (dropout 0.1)": {},
    "dropout 0": {"dropout": 0.0},
    "reverse relations + action mask": {"reverse_relations": True, "action_mask": True},
    "reverse relations + action mask, memoryless": {"reverse_relations": True, "action_mask": True, "history": False},
}


def main(dataset: str, rounds: int = 8) -> None:
    torch.set_num_threads(1)
    seq = training_sequences(TrainConfig(**BASE), dataset)
    set_tokens, capacity = training_set_tokens(TrainConfig(**BASE), seq), batch_capacity(seq)
    runs = {}
    for name, extra in SETTINGS.items():
        cfg = TrainConfig(**BASE, **extra)
        torch.manual_seed(0)
        model = build_model(cfg, sequences_layout(seq))
        runs[name] = (cfg, model, make_optimizer(model, cfg), np.random.default_rng(0))
    seconds: dict = {name: [] for name in runs}
    for round_ in range(rounds):
        for name, (cfg, model, optim, rng) in runs.items():
            start = time.perf_counter()
            for _ in range(5):
                batch = make_batch(seq, rng.integers(len(seq), size=cfg.batch_size), torch.device("cpu"),
                                   capacity=capacity)
                loss = loss_terms(model, batch, cfg, set_tokens)["loss"]
                optim.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
                optim.step()
            if round_:
                seconds[name].append((time.perf_counter() - start) / 5)
    for name, times in seconds.items():
        print(f"{name}: {1 / np.median(times):.2f} steps/s (median of {len(times)} rounds of 5 steps)")


if __name__ == "__main__":
    main(sys.argv[1], *(int(a) for a in sys.argv[2:3]))
