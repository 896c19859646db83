"""``dthrl bench-train``: several training seeds of one configuration trained together as one
batched model (``policies.methods.batched.train_seeds``) against the same seeds trained one after
the other (the lone ``train``), in one run on one machine, for the fixed MTGC-DT, the
object-centric MTGC-DT and the BC MLP with their default configurations.

    dthrl bench-train --dataset runs/datasets/maniskill.h5 --steps 100

Per kind: ``sequential s`` (the wall time of the lone runs, data preparation included, as a
user pays it), ``batched s`` (of the one batched run), their ratio; the same for the training
loops alone (``train``: data preparation left out, it is paid once per run); seed-steps/s of
both loops; and the largest difference between a batched seed's final weights and its lone
run's (float rounding: the two compute the same). The machine's load average at the start and
the end goes into the JSON (the runs share the CPU with whatever else runs).
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from dataclasses import asdict, dataclass, replace
from typing import Optional

import torch

KINDS = ("fixed", "objects", "bc")
"""The fixed MTGC-DT, the object-centric MTGC-DT, the BC MLP."""

MISSING_DATASET = "{path}: no such dataset; make it with `make demos` (ManiSkill demonstrations of both tasks)"


@dataclass
class TrainBenchSettings:
    steps: int = 100
    seeds: int = 5
    kinds: tuple = KINDS
    threads: Optional[int] = None
    """torch's intra-op threads (None: torch's default)."""
    warmup_steps: int = 2
    """an untimed lone and batched run of this many steps per kind first (first calls set kernels up)"""
    rounds: int = 1
    """repetitions of the comparison, the odd ones batched first; times are summed over them"""


def _method(kind: str, steps: int):
    """(registry name, default config with ``steps``) of a benchmark kind."""
    from policies.methods.bc import BCConfig
    from policies.methods.mtgc_dt import TrainConfig

    if kind == "fixed":
        return "mtgc_dt", TrainConfig(steps=steps)
    if kind == "objects":
        return "mtgc_dt", TrainConfig(architecture="objects", steps=steps)
    if kind == "bc":
        return "bc", BCConfig(steps=steps)
    raise ValueError(f"unknown kind {kind!r}; choose from {', '.join(KINDS)}")


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _largest_weight_difference(a_path: str, b_path: str) -> float:
    from policies.methods.checkpoint import load_checkpoint

    a, b = load_checkpoint(a_path)["model"], load_checkpoint(b_path)["model"]
    return max(float((a[k] - b[k]).abs().max()) for k in a)


def run_train_bench(dataset: str, settings: Optional[TrainBenchSettings] = None, progress: bool = True) -> dict:
    """Times of ``settings.seeds`` lone runs and of one batched run of them, per kind, over
    ``settings.rounds`` rounds (odd rounds batched first: a shared machine's load drifts)."""
    from tqdm import tqdm

    from policies.methods.batched import train_seeds
    from policies.methods.bc import train_bc
    from policies.methods.mtgc_dt import train

    s = settings or TrainBenchSettings()
    if not os.path.exists(dataset):
        raise ValueError(MISSING_DATASET.format(path=dataset))
    for kind in s.kinds:
        _method(kind, s.steps)  # an unknown kind fails before anything runs
    if s.threads is not None:
        torch.set_num_threads(s.threads)
    seeds = list(range(s.seeds))
    result: dict = {"settings": asdict(s), "dataset": dataset, "torch": torch.__version__,
                    "threads": torch.get_num_threads(), "cpu": cpu_name(), "cores": os.cpu_count(),
                    "load_average_start": list(os.getloadavg()), "kinds": {}}
    bar = tqdm(total=len(s.kinds) * (1 + s.rounds * (len(seeds) + 1)), desc="bench-train", unit="run",
               disable=not progress)
    with tempfile.TemporaryDirectory(prefix="dthrl-bench-train-") as tmp:
        for kind in s.kinds:
            method, cfg = _method(kind, s.steps)
            lone_train = train if method == "mtgc_dt" else train_bc
            if s.warmup_steps:
                bar.set_postfix(kind=kind, run="warm-up")
                warm = replace(cfg, steps=s.warmup_steps)
                lone_train(warm, os.path.join(tmp, f"{kind}_warm_alone"), dataset, progress=False)
                train_seeds(method, warm, seeds[:2], [os.path.join(tmp, f"{kind}_warm_{seed}") for seed in seeds[:2]],
                            dataset, progress=False)
            bar.update()

            def sequential(folder: str) -> tuple[float, float]:
                """(wall, training-loop) seconds of the seeds' lone runs into ``folder``/<seed>."""
                start, loop = time.perf_counter(), 0.0
                for seed in seeds:
                    bar.set_postfix(kind=kind, run=f"seed {seed} alone")
                    loop += lone_train(replace(cfg, seed=seed), os.path.join(folder, str(seed)), dataset,
                                       progress=False)["seconds"]
                    bar.update()
                return time.perf_counter() - start, loop

            def batched(folder: str) -> tuple[float, float]:
                bar.set_postfix(kind=kind, run=f"{len(seeds)} seeds batched")
                start = time.perf_counter()
                summaries = train_seeds(method, cfg, seeds, [os.path.join(folder, str(seed)) for seed in seeds],
                                        dataset, progress=False)
                bar.update()
                return time.perf_counter() - start, summaries[0]["seconds"]

            rounds = []
            for r in range(s.rounds):
                alone, together = os.path.join(tmp, f"{kind}_{r}_alone"), os.path.join(tmp, f"{kind}_{r}_batched")
                if r % 2:
                    b, a = batched(together), sequential(alone)
                else:
                    a, b = sequential(alone), batched(together)
                rounds.append((a, b))
                difference = max(_largest_weight_difference(os.path.join(alone, str(seed), "ckpt.pt"),
                                                            os.path.join(together, str(seed), "ckpt.pt"))
                                 for seed in seeds)
            seq_wall, seq_loop = (sum(a[i] for a, _ in rounds) for i in (0, 1))
            bat_wall, bat_loop = (sum(b[i] for _, b in rounds) for i in (0, 1))
            seed_steps = s.rounds * len(seeds) * s.steps
            result["kinds"][kind] = {
                "sequential_seconds": seq_wall, "batched_seconds": bat_wall, "speedup": seq_wall / bat_wall,
                "sequential_train_seconds": seq_loop, "batched_train_seconds": bat_loop,
                "train_speedup": seq_loop / bat_loop,
                "round_speedups": [a[0] / b[0] for a, b in rounds],
                "sequential_steps_per_second": seed_steps / seq_loop,
                "batched_steps_per_second": seed_steps / bat_loop,
                "max_weight_difference": difference,
            }
    bar.close()
    result["load_average_end"] = list(os.getloadavg())
    return result


def format_train_bench(r: dict) -> str:
    s = r["settings"]
    lines = [
        f"{s['seeds']} seeds x {s['steps']} steps, batched vs one after the other, {s['rounds']} round(s) "
        f"(torch {r['torch']}, "
        f"{r['threads']} threads, {r['cpu']}, {r['cores']} cores; load average "
        f"{r['load_average_start'][0]:.1f} -> {r['load_average_end'][0]:.1f})",
        f"{'kind':8s} {'sequential s':>12s} {'batched s':>10s} {'speed-up':>9s} {'train speed-up':>15s} "
        f"{'seq steps/s':>12s} {'batched steps/s':>16s} {'max |dw|':>9s}",
    ]
    for kind, k in r["kinds"].items():
        lines.append(
            f"{kind:8s} {k['sequential_seconds']:12.1f} {k['batched_seconds']:10.1f} {k['speedup']:8.2f}x "
            f"{k['train_speedup']:14.2f}x {k['sequential_steps_per_second']:12.1f} "
            f"{k['batched_steps_per_second']:16.1f} {k['max_weight_difference']:9.1e}")
    lines.append("speed-up: sequential / batched wall time (data preparation in); train speed-up and steps/s: "
                 "the training loops only (seed-steps/s); max |dw|: batched vs lone final weights (last round)")
    return "\n".join(lines)
