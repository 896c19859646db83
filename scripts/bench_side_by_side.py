"""Two lone training runs (seeds 0 and 1): one after the other at 2 torch threads vs side by side in
two processes at 1 thread each, as ``dthrl reproduce`` trains them (``ResultsPlan.train_processes``).

    .venv/bin/python scripts/bench_side_by_side.py STEPS KIND    # KIND: fixed | objects | bc

Needs runs/datasets/maniskill.h5 (make demos; objects: runs/datasets/maniskill_n34.h5)."""
import multiprocessing as mp
import sys
import tempfile
import time


def lone(seed: int, threads: int, steps: int, kind: str) -> float:
    """One lone run of ``steps`` training steps; its wall seconds."""
    import torch
    torch.set_num_threads(threads)
    from policies.methods import get_method
    method = get_method("bc" if kind == "bc" else "mtgc_dt")
    over = {"steps": steps, "seed": seed, "eval_every": 0}
    if kind == "objects":
        over["architecture"] = "objects"
    cfg = method.config(**over)
    data = "runs/datasets/maniskill_n34.h5" if kind == "objects" else "runs/datasets/maniskill.h5"
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        method.train(cfg, d, data, resume=False, progress=False)
        return time.perf_counter() - t


if __name__ == "__main__":
    steps, kind = int(sys.argv[1]), sys.argv[2]
    t = time.perf_counter()
    for s in (0, 1):
        lone(s, 2, steps, kind)
    seq = time.perf_counter() - t
    ctx = mp.get_context("spawn")
    t = time.perf_counter()
    with ctx.Pool(2) as pool:
        pool.starmap(lone, [(0, 1, steps, kind), (1, 1, steps, kind)])
    par = time.perf_counter() - t
    print(f"{kind} {steps} steps x 2 seeds: sequential at 2 threads {seq:.1f} s, side by side at 1 thread {par:.1f} s, "
          f"speed-up {seq / par:.2f}x")
