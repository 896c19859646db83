"""How far the oracle and the data PEL distance differ on one rearrangement dataset: the detours
of its training sequences (``build_sequences(data, distance=...)``) under each, and the share of
steps where they agree (docs/rearrange.md, "The data distance (equal information)").

    python scripts/rearrange_distance_detours.py DATASET.h5
"""

import sys
import time

import numpy as np

from policies.data.dataset import load_dataset
from policies.data.sequences import PEL_DISTANCES, build_sequences


def main(path: str) -> None:
    data = load_dataset(path)
    detours = {}
    for distance in PEL_DISTANCES:
        start = time.perf_counter()
        seq = build_sequences(data, distance=distance)
        seconds = time.perf_counter() - start
        d = detours[distance] = seq.detour[seq.mask]
        print(f"{distance}: {len(seq)} sequences, {d.size} steps, detour 0/1/2/3/4: "
              f"{np.bincount(d.astype(int), minlength=5).tolist()}, mean {d.mean():.3f}, {seconds:.0f} s")
    oracle, own = detours["oracle"], detours["data"]
    print(f"same detour on {np.mean(oracle == own):.1%} of steps; data above the oracle on {np.mean(own > oracle):.1%}, "
          f"below on {np.mean(own < oracle):.1%}")


if __name__ == "__main__":
    main(sys.argv[1])
