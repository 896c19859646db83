"""What the path-efficiency loss charges where primitives fail: the per-step detour labels of a
dataset (its training sequences, failed episodes relabelled as MTGC-DT relabels them), split by
whether the step's primitive succeeded, how much of the penalised steps' mass is a failed
primitive's luck rather than a wasted choice, and how many of the unlucky steps were wrong choices
too (their intended effect, ``pel_failures`` intended, is a detour: ``free`` lets them go).

    .venv/bin/python scripts/failure_detours.py runs/datasets/maniskill_failures30.h5 [--distance oracle|data]

Prints one JSON object."""

from __future__ import annotations

import argparse
import json

import numpy as np


def failure_detours(path: str, distance: str = "oracle") -> dict:
    """Counts and mean detours (oracle or data distance) of the dataset's training steps, by
    whether their primitive failed although its macro-action applied (``failed_steps``; an
    inapplicable macro-action's failure is counted apart)."""
    from policies.data.dataset import load_dataset
    from policies.data.sequences import detours, episode_detours, failed_steps, hindsight, step_distances

    data = load_dataset(path)
    episodes = data.episodes()
    plan_lengths = step_distances(distance, episodes)
    rows = []  # (primitive failed though applicable, inapplicable, detour, intended detour)
    for ep in episodes:
        ep = ep if ep.success else hindsight(ep)
        if ep is None or ep.length == 0:
            continue
        unlucky = failed_steps(ep, "free")
        inapplicable = ~np.asarray(ep.primitive_success, bool) & ~unlucky
        for row in zip(unlucky, inapplicable, detours(ep.states, plan_lengths), episode_detours(ep, plan_lengths, "intended")):
            rows.append((bool(row[0]), bool(row[1]), float(row[2]), float(row[3])))
    failed = np.array([r[0] for r in rows])
    detour = np.array([r[2] for r in rows])
    penalised = detour > 0
    intended = np.array([r[3] for r in rows])
    return {
        "dataset": path, "distance": distance, "steps": len(rows), "failed_steps": int(failed.sum()),
        "inapplicable_steps": int(sum(r[1] for r in rows)),
        "penalised_steps": int(penalised.sum()),
        "failed_share_of_penalised": float((failed & penalised).sum() / max(1, penalised.sum())),
        "penalised_share_of_failed": float((failed & penalised).sum() / max(1, failed.sum())),
        "mean_detour_failed": float(detour[failed].mean()) if failed.any() else None,
        "mean_detour_succeeded": float(detour[~failed].mean()) if (~failed).any() else None,
        "penalty_mass_on_failed": float(np.expm1(detour[failed]).sum() / max(1e-9, np.expm1(detour).sum())),
        "failed_steps_wrong_as_intended": int((failed & (intended > 0)).sum()),
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dataset")
    parser.add_argument("--distance", choices=("oracle", "data"), default="oracle")
    args = parser.parse_args()
    print(json.dumps(failure_detours(args.dataset, args.distance)))
