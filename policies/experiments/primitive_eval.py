"""Measurements of the learned approach and of perception mode (``dthrl eval-primitive``,
``dthrl eval-perception``).

- :func:`evaluate_approach`: the learned approach policy vs the scripted segment on the same random
  (start, target) pairs: success (within ``REACH_TOL``) and control steps.
- :func:`evaluate_perception`: the camera estimate of every cube vs the simulator's ground truth,
  over scenes taken from real episodes (the expert has run 0-3 macro-actions of each, so there
  are towers, cubes in bins and the hand in all sorts of places).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from policies.core import geometry as g
from policies.core.controller import make_controller
from policies.core.expert import SymbolicExpert
from policies.core.state import decode_state
from policies.core.tasks import get_task, symbolic_state
from policies.primitives import approach as ap


@dataclass
class ApproachReport:
    """Learned vs scripted approach on the same targets; steps are means over successes."""

    backend: str
    targets: int
    learned_success: float
    learned_mean_steps: float
    learned_mean_error_mm: float
    scripted_success: float
    scripted_mean_steps: float
    scripted_mean_error_mm: float
    seconds: float

    def to_dict(self) -> dict:
        return asdict(self)


def evaluate_approach(
    policy: str = ap.SHIPPED_APPROACH, backend: str = "maniskill", targets: int = 200, seed: int = 500_000,
    progress: bool = True,
) -> ApproachReport:
    """Run the learned approach and the scripted one from the same starts to the same targets.

    ``policy``: a weights-only approach policy ``.pt`` (default: the shipped one); a ``.zip`` or
    a file that would unpickle code is refused with a ``ValueError`` before any simulator starts.
    Target k: the scene of seed ``seed + k``, the TCP moved (scripted, not counted) to a random
    start in ``TARGET_BOX``, then a random target; both approaches get ``MAX_REACH_STEPS``."""
    from tqdm import tqdm

    from policies.primitives.approach_env import ApproachEnv

    policy_net = ap.ApproachPolicy(policy)  # first: a refused file stops here, before any simulator
    start = time.perf_counter()
    results = {}
    for mode in ("learned", "scripted"):
        env = ApproachEnv(backend=backend, random_start=True)
        learned = policy_net if mode == "learned" else None
        outcomes = []
        bar = tqdm(range(targets), desc=f"approach {mode}/{backend}", unit="target", disable=not progress, leave=False)
        for k in bar:
            obs, _ = env.reset(seed=seed + k, options={"new_scene": True})
            if learned is None:
                reached, steps, error = env.scripted_reach()
            else:
                steps, done = 0, False
                while not done:
                    obs, _, terminated, truncated, info = env.step(learned.act(env.tcp, env.target))
                    steps += 1
                    done = terminated or truncated
                reached, error = info["reached"], info["distance"]
            outcomes.append((reached, steps, error))
            bar.set_postfix(success=f"{sum(o[0] for o in outcomes)}/{len(outcomes)}")
        env.close()
        wins = [o for o in outcomes if o[0]]
        results[mode] = (
            len(wins) / targets,
            float(np.mean([o[1] for o in wins])) if wins else float("nan"),
            float(np.mean([o[2] for o in outcomes]) * 1000),
        )
    return ApproachReport(backend, targets, *results["learned"], *results["scripted"], time.perf_counter() - start)


@dataclass
class PerceptionReport:
    """Camera estimates vs ground truth, over every cube a primitive could target (not in the hand,
    nothing on top of it) of every scene (mm)."""

    task: str
    backend: str
    perception: str
    scenes: int
    cubes: int
    covered_skipped: int  # cubes under another one: no primitive targets them
    not_visible: int
    mean_error_mm: float
    median_error_mm: float
    p95_error_mm: float
    max_error_mm: float
    mean_offset_mm: list
    seconds: float

    def to_dict(self) -> dict:
        return asdict(self)


def evaluate_perception(
    task: str, backend: str = "maniskill", scenes: int = 200, seed: int = 600_000, progress: bool = True,
    controller=None, perception: str = "camera",
) -> PerceptionReport:
    """Camera estimates of the cubes in ``scenes`` scenes (seed ``seed + i``, after ``i % 4``
    expert macro-actions) vs the simulator's positions: every cube a primitive could target, i.e.
    not held and with nothing on it (a covered cube's top face is not in view, by design).
    ``perception``: a camera mode of ``PERCEPTION_MODES``; a noisy one corrupts each scene's frames
    (``SENSOR_NOISE``, drawn from ``seed``) before the estimate, as the primitives see them."""
    from tqdm import tqdm

    from policies.primitives.perception import SENSOR_NOISE, estimate_cube_position, sense, uses_camera

    if not uses_camera(perception):
        raise ValueError(f"perception {perception!r} renders no camera")
    noise, rng = SENSOR_NOISE.get(perception), np.random.default_rng(seed)

    spec = get_task(task)
    own = controller is None
    controller = controller or make_controller(backend, spec, perception="camera")
    expert = SymbolicExpert(spec)
    errors, missing, covered = [], 0, 0
    start = time.perf_counter()
    try:
        for i in tqdm(range(scenes), desc=f"perception {task}/{backend}", unit="scene", disable=not progress, leave=False):
            state = controller.reset(seed=seed + i)
            for _ in range(i % 4):
                action = expert.act(state)
                if action is None:
                    break
                controller.execute(action)
                state = controller.abstract_state()
            truth = decode_state(state)
            supports = symbolic_state(state).supports
            frames, depth_std = sense(controller.capture_rgbd(), noise, rng)
            for cube in range(len(truth.cube_pos)):
                if cube == truth.held:
                    continue
                if any(s == g.SUPPORT_ON_CUBE + cube for s in supports):
                    covered += 1
                    continue
                estimate = estimate_cube_position(frames, cube, depth_std)
                if estimate is None:
                    missing += 1
                else:
                    errors.append(estimate - truth.cube_pos[cube])
    finally:
        if own:
            controller.close()
    errors = np.asarray(errors).reshape(-1, 3) * 1000
    norms = np.linalg.norm(errors, axis=1)
    stat = (lambda f: float(f(norms))) if len(norms) else (lambda f: float("nan"))
    return PerceptionReport(
        task, backend, perception, scenes, len(norms) + missing, covered, missing, stat(np.mean), stat(np.median),
        stat(lambda n: np.percentile(n, 95)), stat(np.max), np.round(errors.mean(0), 3).tolist() if len(norms) else [],
        time.perf_counter() - start,
    )


def format_perception(r: PerceptionReport) -> str:
    return (
        f"perception ({r.perception}) on {r.task} ({r.backend}), {r.scenes} scenes, {r.cubes} targetable cubes "
        f"({r.covered_skipped} covered ones skipped): "
        f"error mean {r.mean_error_mm:.2f} mm, median {r.median_error_mm:.2f}, p95 {r.p95_error_mm:.2f}, "
        f"max {r.max_error_mm:.2f}; not visible {r.not_visible}; mean offset (x, y, z) {r.mean_offset_mm} mm; "
        f"{r.seconds:.0f} s"
    )


def format_approach(r: ApproachReport) -> str:
    return "\n".join([
        f"approach over {r.targets} random targets ({r.backend}):",
        f"  learned   success {r.learned_success:6.1%}   mean steps {r.learned_mean_steps:5.1f}   "
        f"mean final error {r.learned_mean_error_mm:.2f} mm",
        f"  scripted  success {r.scripted_success:6.1%}   mean steps {r.scripted_mean_steps:5.1f}   "
        f"mean final error {r.scripted_mean_error_mm:.2f} mm",
        f"  ({r.seconds:.0f} s)",
    ])

