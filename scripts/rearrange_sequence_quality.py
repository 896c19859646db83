"""The training sequences of one rearrangement dataset by episode quality: how many are relabelled
and how the oracle PEL distance charges their steps (docs/rearrange.md, "A recipe that learns").

    python scripts/rearrange_sequence_quality.py DATASET.h5
"""

import sys

from policies.data.dataset import QUALITIES, load_dataset
from policies.data.sequences import build_sequences
from policies.methods.mtgc_dt import TrainConfig


def main(path: str) -> None:
    max_steps = TrainConfig(architecture="objects").model_config(32, "rearrange").max_steps  # as dthrl train keeps them
    seq = build_sequences(load_dataset(path), max_steps=max_steps)
    for index, quality in enumerate(QUALITIES):
        rows = seq.quality == index
        if not rows.any():
            continue
        mask = seq.mask[rows]
        detour = seq.detour[rows][mask]
        print(f"{quality}: {int(rows.sum())} sequences ({int(seq.relabelled[rows].sum())} relabelled), {int(mask.sum())} "
              f"steps, mean length {mask.sum(1).mean():.1f}; detour 0: {(detour == 0).mean():.1%}, "
              f"1: {(detour == 1).mean():.1%}, 2 or more: {(detour >= 2).mean():.1%}")


if __name__ == "__main__":
    main(sys.argv[1])
