"""Cross-simulator parity: the same episode and the same macro-actions in ManiSkill and robosuite.

For each seed, the ManiSkill backend samples an episode; its initial abstract state is turned into
an :class:`~policies.core.tasks.EpisodeConfig` and set up in robosuite; the ManiSkill episode's optimal
plan is then executed in both simulators, macro-action by macro-action, and the cube positions of
the two abstract states are compared after each one.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from policies.core.controller import make_controller
from policies.core.tasks import EpisodeConfig, get_task, read_scene


@dataclass
class ParityEpisode:
    seed: int
    actions: list[int]
    errors: list[float]
    """Max cube position difference (m) between the simulators: initially, then after each action."""
    success: dict[str, bool]
    primitive_failures: list[str] = field(default_factory=list)


@dataclass
class ParityReport:
    task: str
    episodes: int
    num_cubes: int
    tolerance: float
    both_succeeded: float
    """Fraction of episodes in which the plan succeeded in both simulators."""
    success_rate: dict[str, float]
    within_tolerance: float
    """Fraction of episodes whose cube positions agreed within ``tolerance`` after every action."""
    max_error: float
    mean_error: float
    """Mean over all compared states of the max cube position difference (m)."""
    worst_seeds: list[int]

    def to_dict(self) -> dict:
        return asdict(self)


def _cube_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.linalg.norm(read_scene(a).cube_pos - read_scene(b).cube_pos, axis=1)))


def run_parity(task: str, episodes: int = 50, seed: int = 0, tolerance: float = 0.01, progress: bool = True,
               num_cubes: int = 3, initial_towers: bool = False):
    """Parity over seeds ``seed .. seed+episodes-1`` in scenes of ``num_cubes`` cubes (starting
    in towers if asked); returns (ParityReport, [ParityEpisode])."""
    from tqdm import tqdm

    spec = get_task(task, num_cubes, initial_towers)
    sims = {name: make_controller(name, spec) for name in ("maniskill", "robosuite")}
    records: list[ParityEpisode] = []
    try:
        for s in tqdm(range(seed, seed + episodes), desc=f"parity {task}", unit="ep", disable=not progress, leave=False):
            start = sims["maniskill"].reset(seed=s)
            config = EpisodeConfig.from_abstract_state(start)
            other = sims["robosuite"].reset(seed=s, options={"episode_config": config})
            plan = spec.optimal_plan(start) or []
            record = ParityEpisode(s, plan, [_cube_error(start, other)], {})
            for action in plan:
                for name, sim in sims.items():
                    result = sim.execute(action)
                    if not result.success:
                        record.primitive_failures.append(f"{name}: {result.reason}")
                record.errors.append(_cube_error(sims["maniskill"].abstract_state(), sims["robosuite"].abstract_state()))
            record.success = {name: bool(sim.evaluate()["success"]) for name, sim in sims.items()}
            records.append(record)
    finally:
        for sim in sims.values():
            sim.close()
    worst = sorted(records, key=lambda r: -max(r.errors))[:5]
    all_errors = [e for r in records for e in r.errors]
    report = ParityReport(
        task=task,
        episodes=len(records),
        num_cubes=num_cubes,
        tolerance=tolerance,
        both_succeeded=float(np.mean([all(r.success.values()) for r in records])),
        success_rate={name: float(np.mean([r.success[name] for r in records])) for name in sims},
        within_tolerance=float(np.mean([max(r.errors) <= tolerance for r in records])),
        max_error=float(max(all_errors)),
        mean_error=float(np.mean(all_errors)),
        worst_seeds=[r.seed for r in worst],
    )
    return report, records


def format_parity(report: ParityReport) -> str:
    lines = [
        f"parity on {report.task} ({report.num_cubes} cubes), {report.episodes} episodes (ManiSkill scene and plan "
        "replayed in robosuite):",
        f"  plan succeeded in both       {report.both_succeeded:.1%}",
    ]
    lines += [f"  success in {name:<17} {rate:.1%}" for name, rate in report.success_rate.items()]
    lines += [
        f"  cube positions within {report.tolerance * 100:.0f} cm  {report.within_tolerance:.1%} of episodes (after every action)",
        f"  max / mean difference        {report.max_error * 1000:.1f} / {report.mean_error * 1000:.1f} mm",
        f"  worst seeds                  {', '.join(map(str, report.worst_seeds))}",
    ]
    return "\n".join(lines)
