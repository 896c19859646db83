"""Mixed-quality demonstration collection in the simulator's native format.

    dthrl collect --task stack --backend maniskill --episodes 1000 --expert-fraction 0.05 \\
        --workers 2 --seed 0 --out runs/demos/stack_maniskill.h5

Episode ``i`` uses simulator seed ``seed + i``, its quality label comes from a seeded shuffle of
the requested mix and its random choices from ``default_rng([seed, i])``: the file is a function of
the arguments (worker count and interruptions included). Finished episodes go to
``OUT.parts/`` one file each; ``--resume`` continues an interrupted run there and the native file
is assembled atomically at the end (``demos.native``).

    dthrl collect --checkpoint runs/train/mine/ckpt.pt --task stack --backend maniskill --episodes 100

records a trained policy's rollouts instead (``policies.evaluation.rollouts.collect_policy``): the same native file, its episodes
labelled ``suboptimal`` (neither the planner nor random), the checkpoint named in its settings.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Callable, Optional, Sequence

import numpy as np

from demos.episodes import Behaviour, EpisodeJob, RecordedEpisode, check_quality_mix, quality_jobs, run_episode
from demos.native import NATIVE_SUFFIX, DemoFileError, completed_parts, finalize, refuse_existing, write_part
from policies.core.controller import CONTROL_PATHS, check_scene, injected_failures
from policies.core.executor import Executor, Workers, executor_of
from policies.core.tasks import get_task, task_size_kwargs

MANIFEST = "manifest.json"
SCENE_FIELDS = ("num_cubes", "initial_towers")
"""The scene fields of a :class:`CollectionSpec`."""
MIX_FIELDS = ("expert_fraction", "suboptimal_fraction", "detour_prob", "noise")
"""The fields of a :class:`CollectionSpec` that a policy's collection (``policies.evaluation.rollouts.collect_policy``) does not use."""
POLICY_QUALITY = "suboptimal"
"""The quality label of a policy's episodes."""


@dataclass(frozen=True)
class CollectionSpec:
    """What to collect (everything the file's content depends on).

    Attributes:
        task, backend: which task in which simulator.
        episodes: how many.
        expert_fraction: share of ``expert`` episodes; ``suboptimal_fraction`` of ``suboptimal``
            ones; the rest are ``random``.
        detour_prob, noise: see :class:`demos.episodes.Behaviour`.
        seed: first simulator seed.
        control: how the primitives drive the robot (``policies.core.controller.CONTROL_PATHS``):
            "joint" (joint-position targets, the default) or "ee_pose" (the old TCP-pose path);
            the native file records the simulator's control mode it implies.
        failure_rate: injected failures: each grasp and placement fails on purpose with this
            probability (``policies.core.controller.injected_failures``; the stochastic-primitive
            setting of the results), decided by the episode seed; 0 by default.
        num_cubes, initial_towers: the scene's size and start (``policies.core.tasks.get_task``).
    """

    task: str
    backend: str = "maniskill"
    episodes: int = 100
    expert_fraction: float = 0.05
    suboptimal_fraction: float = 0.25
    detour_prob: float = 0.3
    noise: float = 0.0
    seed: int = 0
    control: str = "joint"
    failure_rate: float = 0.0
    num_cubes: int = 3
    initial_towers: bool = False

    def __post_init__(self):
        check_scene(self.backend, get_task(self.task, self.num_cubes, self.initial_towers))
        if self.control not in CONTROL_PATHS:
            raise ValueError(f"control must be one of {', '.join(CONTROL_PATHS)}, got {self.control!r}")
        if self.backend not in NATIVE_SUFFIX:
            raise ValueError(f"unknown backend {self.backend!r}; choose one of {', '.join(NATIVE_SUFFIX)}")
        check_quality_mix(self.episodes, self.expert_fraction, self.suboptimal_fraction, failure_rate=self.failure_rate)
        Behaviour(self.detour_prob, self.noise)  # validates

    @property
    def behaviour(self) -> Behaviour:
        return Behaviour(self.detour_prob, self.noise)

    def qualities(self) -> list[str]:
        """The quality label of each episode: the requested mix in a seeded random order."""
        return [job.quality for job in self.jobs()]

    def jobs(self) -> list[EpisodeJob]:
        return quality_jobs(self.episodes, self.expert_fraction, self.suboptimal_fraction, self.seed)

    def settings(self) -> dict:
        """What the file records of this spec: every field, the scene's only where it is not the
        3-cube default (so 3-cube files are what they were before sizes existed)."""
        default = {f.name: f.default for f in fields(self) if f.name in SCENE_FIELDS}
        return {k: v for k, v in asdict(self).items() if k not in default or v != default[k]}

    def scene_kwargs(self) -> dict:
        """The env kwargs of the scene (none for the 3-cube default)."""
        return task_size_kwargs(get_task(self.task, self.num_cubes, self.initial_towers))

    def describe(self) -> str:
        return (
            f"{self.episodes} {self.task} episodes: {self.expert_fraction:.0%} expert, "
            f"{self.suboptimal_fraction:.0%} suboptimal (detour probability {self.detour_prob}), rest random; "
            f"macro-action noise {self.noise}; seeds {self.seed}..{self.seed + self.episodes - 1}"
            + (f"; grasps and placements fail at {self.failure_rate:.0%} (injected)" if self.failure_rate else "")
            + (f"; {self.num_cubes} cubes" if self.num_cubes != 3 else "")
            + ("; starting in towers" if self.initial_towers else "")
        )


@dataclass
class CollectReport:
    """Summary of a finished collection (the keys of ``dthrl collect --json``)."""

    out: str
    task: str
    backend: str
    episodes: int
    recorded_now: int
    """Episodes recorded in this run (the rest came from an interrupted run via ``--resume``)."""
    success_rate: float
    qualities: dict[str, int]
    success_by_quality: dict[str, float]
    workers: Optional[int]
    """The executor's worker count (None: Ray with every CPU of the cluster)."""
    executor: str
    """Where the episodes ran (``Executor.describe``)."""
    seconds: float
    episodes_per_second: float
    """Episodes recorded in this run per second of wall time."""
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


# ---- worker side ----------------------------------------------------------------------------

_WORKER: dict[str, Any] = {}


def file_metadata(env) -> dict:
    """The native file's environment description, from the recorder of a hierarchical env made
    with ``record=True`` (:class:`policies.core.recording.EpisodeRecorder`)."""
    return env.controller.recorder.file_metadata()


def _init_worker(task: str, backend: str, behaviour, rng_base: int, control: str = "joint",
                 failure_rate: float = 0.0, scene: Optional[dict] = None) -> None:
    from policies.core.hier_env import HierarchicalEnv

    _close_worker()
    failures = {"failure_probs": injected_failures(failure_rate)} if failure_rate else {}
    env = HierarchicalEnv(task, backend, record=True, control=control, **failures, **(scene or {}))
    _WORKER.update(env=env, behaviour=behaviour, rng_base=rng_base, meta=file_metadata(env))


def _run_job(job: EpisodeJob) -> tuple[RecordedEpisode, dict]:
    rec = run_episode(_WORKER["env"], job, _WORKER["behaviour"], (_WORKER["rng_base"], job.index))
    return rec, _WORKER["meta"]


def _close_worker() -> None:
    if "env" in _WORKER:
        _WORKER.pop("env").close()


# ---- main side ------------------------------------------------------------------------------


def _prepare(out: str, settings: dict, resume: bool, overwrite: bool) -> tuple[str, dict]:
    """Check the output paths; return the parts folder and its manifest."""
    parts_dir = out + ".parts"
    refuse_existing(out, overwrite)
    manifest_path = os.path.join(parts_dir, MANIFEST)
    if os.path.isdir(parts_dir):
        if not resume:
            raise DemoFileError(
                f"{parts_dir} holds an interrupted run; pass --resume to continue it or delete the folder"
            )
        try:
            with open(manifest_path) as f:
                manifest = json.load(f)
        except (OSError, ValueError):
            raise DemoFileError(f"{parts_dir}: no readable {MANIFEST}; delete the folder and start again") from None
        if manifest["settings"] != settings:
            diff = sorted(k for k in set(settings) | set(manifest["settings"]) if settings.get(k) != manifest["settings"].get(k))
            raise DemoFileError(f"{parts_dir} was started with other settings ({', '.join(diff)}); "
                                "rerun with the same arguments or delete the folder")
        return parts_dir, manifest
    os.makedirs(parts_dir)
    manifest = {"settings": settings, "file_meta": None}
    _write_manifest(parts_dir, manifest)
    return parts_dir, manifest


def _write_manifest(parts_dir: str, manifest: dict) -> None:
    path = os.path.join(parts_dir, MANIFEST)
    with open(path + ".tmp", "w") as f:
        json.dump(manifest, f)
    os.replace(path + ".tmp", path)


def record_jobs(
    task: str,
    backend: str,
    jobs: Sequence[EpisodeJob],
    behaviour,
    rng_base: int,
    out: str,
    settings: dict,
    workers: Workers = 1,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    description: str = "",
    on_episode: Optional[Callable[[RecordedEpisode], None]] = None,
    control: str = "joint",
    failure_rate: float = 0.0,
    scene: Optional[dict] = None,
) -> CollectReport:
    """Record ``jobs`` on ``workers`` (a process count or an :class:`~policies.core.executor.Executor`)
    into the native file ``out`` (resumable), the primitives on the ``control`` path, failing at
    ``failure_rate``, in the ``scene`` (``num_cubes`` / ``initial_towers`` env kwargs; default
    the 3-cube scene) (``CollectionSpec``). Each episode's part file is written here, as its
    result arrives, whichever machine ran it."""
    from tqdm import tqdm

    executor = executor_of(workers)
    executor.require()
    out_dir = os.path.dirname(os.path.abspath(out))
    os.makedirs(out_dir, exist_ok=True)
    parts_dir, manifest = _prepare(out, settings, resume, overwrite)
    done = completed_parts(parts_dir)
    pending = [j for j in jobs if j.index not in done]
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(pending), desc=f"collect {task}/{backend}", unit="ep",
               disable=not progress, smoothing=0.05)
    start = time.perf_counter()
    recorded, successes = 0, 0

    def accept(rec: RecordedEpisode, meta: dict) -> None:
        nonlocal recorded, successes
        if manifest["file_meta"] is None:
            manifest["file_meta"] = meta
            _write_manifest(parts_dir, manifest)
        write_part(parts_dir, rec)
        recorded += 1
        successes += rec.macro.success
        if on_episode is not None:
            on_episode(rec)
        bar.set_postfix(success=f"{successes / recorded:.0%}", refresh=False)
        bar.update()

    try:
        for rec, meta in executor.map(_init_worker, (task, backend, behaviour, rng_base, control, failure_rate, scene),
                                      _run_job, pending, close=_close_worker):
            accept(rec, meta)
    except KeyboardInterrupt:
        bar.close()
        raise KeyboardInterrupt(
            f"{recorded} new episodes kept in {parts_dir}; rerun the same command with --resume to continue"
        ) from None
    finally:
        bar.close()
    seconds = time.perf_counter() - start
    parts = completed_parts(parts_dir)
    ordered = [parts[j.index] for j in jobs]
    if manifest["file_meta"] is None:
        raise DemoFileError(f"{parts_dir}: no file metadata recorded; delete the folder and start again")
    collection = {**settings, "description": description}
    finalize(backend, out, ordered, manifest["file_meta"], collection)
    shutil.rmtree(parts_dir)
    return summarize_file(out, recorded, executor, seconds)


def summarize_file(out: str, recorded: int, executor: Executor, seconds: float) -> CollectReport:
    from demos.summary import inspect_file

    summary = inspect_file(out)
    return CollectReport(
        out=out,
        task="/".join(summary["tasks"]),
        backend=summary["format"],
        episodes=summary["episodes"],
        recorded_now=recorded,
        success_rate=summary["success_rate"],
        qualities=summary["qualities"],
        success_by_quality=summary["success_by_quality"],
        workers=executor.workers,
        executor=executor.describe(),
        seconds=seconds,
        episodes_per_second=recorded / max(seconds, 1e-9),
    )


def default_out(task: str, backend: str) -> str:
    return os.path.join("runs", "demos", f"{task}_{backend}{NATIVE_SUFFIX[backend]}")


def collect(spec: CollectionSpec, out: Optional[str] = None, workers: Workers = 1, resume: bool = False,
            overwrite: bool = False, progress: bool = True) -> CollectReport:
    """Collect ``spec`` into ``out`` (default ``runs/demos/<task>_<backend>.h5|.hdf5``)."""
    out = out or default_out(spec.task, spec.backend)
    suffix = NATIVE_SUFFIX[spec.backend]
    if not out.endswith(suffix):
        raise ValueError(f"{spec.backend} demo files end in {suffix}: got {out}")
    settings = {"kind": "collect", **spec.settings()}
    return record_jobs(spec.task, spec.backend, spec.jobs(), spec.behaviour, spec.seed, out, settings,
                       workers=workers, resume=resume, overwrite=overwrite, progress=progress,
                       description=spec.describe(), control=spec.control, failure_rate=spec.failure_rate,
                       scene=spec.scene_kwargs())


# ---- the rearrangement family: macro-level datasets from the symbolic backend ------------------

REARRANGE_BACKENDS = ("symbolic",)
"""Where :class:`RearrangeCollectionSpec` records: the symbolic backend has no native format, so its
episodes go straight to a training dataset. ``dthrl collect --task rearrange --backend
maniskill|robosuite`` records the simulators' native files instead (``demos.rearrange``)."""


@dataclass(frozen=True)
class RearrangeCollectionSpec:
    """A mixed-quality collection of ``DTHRL-Rearrange-v0`` episodes (everything the file depends on).

    Attributes:
        episodes: how many; episode ``i`` has ``sizes[i % len(sizes)]`` cubes, seed ``seed + i``,
            its random choices from ``default_rng([seed, i])``.
        sizes: cube counts (3-10). num_places: table places (None: the family's default per size).
        expert_fraction, suboptimal_fraction, detour_prob, noise: the mix of :class:`CollectionSpec`:
            ``expert`` is the family's expert (``RearrangeExpert``, reading the observation);
            ``suboptimal`` the expert with, at each step with probability ``detour_prob``, a random
            macro-action instead; ``random`` random macro-actions until success or the step limit.
            Every random action is drawn uniformly from the actions legal *as observed*
            (``info["action_mask"]``), so the data hold no refused steps.
        state, perception: what the episodes' ``states`` are (``rearrange_observation``; the true
            state is stored beside them as ``true_states`` whatever the setting).
        failure_rate: injected failures of each grasp and placement.
    """

    episodes: int = 100
    sizes: tuple = (3, 4, 5, 6)
    num_places: Optional[int] = None
    expert_fraction: float = 0.05
    suboptimal_fraction: float = 0.25
    detour_prob: float = 0.3
    noise: float = 0.0
    seed: int = 0
    state: str = "camera"
    perception: str = "camera"
    failure_rate: float = 0.0
    backend: str = "symbolic"

    def __post_init__(self):
        from policies.core.rearrange import get_rearrange_task
        from policies.core.rearrange_observation import checked_setting

        if self.backend not in REARRANGE_BACKENDS:
            raise ValueError(f"a rearrangement training dataset records in the symbolic backend only (the simulators' "
                             f"native demo files: demos.rearrange); got --backend {self.backend}")
        check_quality_mix(self.episodes, self.expert_fraction, self.suboptimal_fraction, failure_rate=self.failure_rate)
        if not self.sizes:
            raise ValueError("no cube counts")
        for n in self.sizes:
            get_rearrange_task(n, self.num_places)  # one-line StructureError for a bad size
        Behaviour(self.detour_prob, self.noise)  # validates
        checked_setting(self.state, self.perception)

    def qualities(self) -> list[str]:
        return [job.quality for job in quality_jobs(self.episodes, self.expert_fraction, self.suboptimal_fraction, self.seed)]

    def describe(self) -> str:
        return (f"{self.episodes} rearrange episodes (symbolic; {', '.join(map(str, self.sizes))} cubes in turn; state "
                f"{self.state}, perception {self.perception}): {self.expert_fraction:.0%} expert, "
                f"{self.suboptimal_fraction:.0%} suboptimal (detour probability {self.detour_prob}), rest random, random "
                f"actions legal as observed; macro-action noise {self.noise}; seeds {self.seed}..{self.seed + self.episodes - 1}"
                + (f"; grasps and placements fail at {self.failure_rate:.0%} (injected)" if self.failure_rate else ""))


def rearrange_episode(env, quality: str, seed: int, rng: np.random.Generator, spec: RearrangeCollectionSpec,
                      expert=None):
    """One episode of ``quality`` in a symbolic ``DTHRL-Rearrange-v0`` env, as a
    :class:`~policies.data.dataset.MacroEpisode` with its true states and observed action masks."""
    from policies.core.rearrange_expert import RearrangeExpert
    from policies.data.dataset import MacroEpisode

    expert = expert or RearrangeExpert()
    expert.reset()
    controller = env.unwrapped.controller
    obs, info = env.reset(seed=seed)
    optimal = info["optimal_plan_length"]
    states, trues, masks, actions, durations, rewards, ok, reasons = [obs], [controller.true_state()], [], [], [], [], [], []
    terminated = truncated = False

    def random_legal(mask: np.ndarray) -> int:
        legal = np.flatnonzero(mask)
        return int(rng.choice(legal)) if len(legal) else int(rng.integers(len(mask)))

    while not (terminated or truncated):
        mask = np.asarray(info["action_mask"], bool)
        if quality == "random":
            action = random_legal(mask)
        else:
            action = expert.act(obs)
            detour = quality == "suboptimal" and rng.random() < spec.detour_prob
            if action is None or detour:  # the expert believes it done (a misread frame), or a detour
                expert.not_taken()
                action = random_legal(mask)
        if spec.noise > 0 and rng.random() < spec.noise:
            expert.not_taken()
            action = random_legal(mask)
        masks.append(mask)
        obs, reward, terminated, truncated, info = env.step(action)
        states.append(obs)
        trues.append(controller.true_state())
        actions.append(action)
        durations.append(info["duration"])
        rewards.append(reward)
        ok.append(info["primitive_success"])
        reasons.append(info["failure_reason"] or "")
    task = env.unwrapped.task
    return MacroEpisode(
        task=task.name, task_id=task.task_id, states=np.stack(states).astype(np.float32),
        actions=np.array(actions, np.int64), durations=np.array(durations, np.int64),
        rewards=np.array(rewards, np.float32), primitive_success=np.array(ok, bool), quality=quality,
        success=bool(info.get("success", False)), optimal_plan_length=-1 if optimal is None else int(optimal),
        seed=int(seed), backend="symbolic", episode_config=controller.episode_config.to_dict(), failure_reasons=reasons,
        true_states=np.stack(trues).astype(np.float32), action_masks=np.stack(masks) if masks else np.zeros((0, task.num_actions), bool),
    )


def collect_rearrange(spec: RearrangeCollectionSpec, out: Optional[str] = None, overwrite: bool = False,
                      progress: bool = True) -> CollectReport:
    """Collect ``spec`` into the training dataset ``out`` (default
    ``runs/datasets/rearrange_symbolic.h5``; written atomically: an interrupted run leaves nothing,
    and reruns in seconds)."""
    import gymnasium as gym
    from tqdm import tqdm

    import policies  # noqa: F401 (registers the ids)
    from policies.core.controller import injected_failures
    from policies.core.rearrange_expert import RearrangeExpert
    from policies.data.dataset import write_dataset

    out = out or os.path.join("runs", "datasets", "rearrange_symbolic.h5")
    if not out.endswith(".h5"):
        raise ValueError(f"a training dataset ends in .h5: got {out}")
    refuse_existing(out, overwrite)
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    kwargs = {"state": spec.state, "perception": spec.perception}
    if spec.failure_rate:
        kwargs["failure_probs"] = injected_failures(spec.failure_rate)
    envs = {n: gym.make("DTHRL-Rearrange-v0", backend="symbolic", num_cubes=n, num_places=spec.num_places,
                        disable_env_checker=True, **kwargs) for n in spec.sizes}
    expert = RearrangeExpert()
    episodes = []
    start = time.perf_counter()
    bar = tqdm(total=spec.episodes, desc="collect rearrange/symbolic", unit="ep", disable=not progress)
    try:
        for i, quality in enumerate(spec.qualities()):
            n = spec.sizes[i % len(spec.sizes)]
            episodes.append(rearrange_episode(envs[n], quality, spec.seed + i, np.random.default_rng([spec.seed, i]),
                                              spec, expert))
            bar.update()
    finally:
        bar.close()
        for env in envs.values():
            env.close()
    write_dataset(out, episodes, sources=[json.dumps({"kind": "collect", "task": "rearrange", **asdict(spec),
                                                      "description": spec.describe()})])
    seconds = time.perf_counter() - start
    counts = {q: sum(e.quality == q for e in episodes) for q in ("expert", "suboptimal", "random")}
    return CollectReport(
        out=out, task="rearrange", backend="symbolic", episodes=len(episodes), recorded_now=len(episodes),
        success_rate=float(np.mean([e.success for e in episodes])), qualities=counts,
        success_by_quality={q: float(np.mean([e.success for e in episodes if e.quality == q])) for q in counts if counts[q]},
        workers=1, executor="in process", seconds=seconds, episodes_per_second=len(episodes) / max(seconds, 1e-9),
        extra={"sizes": list(spec.sizes), "state": spec.state, "perception": spec.perception,
               "macro_steps": int(sum(e.length for e in episodes))},
    )
