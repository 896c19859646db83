"""Rearrangement demonstrations (``DTHRL-Rearrange-v0``) in the simulators' native formats.

    from demos.rearrange import RearrangeDemoSpec, collect_rearrange
    collect_rearrange(RearrangeDemoSpec(num_cubes=4, episodes=20, state="true"), "runs/demos/rearrange4.h5")
    collect_rearrange(RearrangeDemoSpec(num_cubes=4, episodes=20, backend="robosuite"), "runs/demos/rearrange4.hdf5")
    dthrl collect --task rearrange --backend maniskill|robosuite --num-cubes 4 --episodes 20 --out ...

ManiSkill:
The file is the one the stack/sort collection writes (``demos.native``, ``maniskill_dthrl.recording``):
``NAME.h5`` + ``NAME.json``, every control step of every episode under ``traj_<i>``, replayable by
ManiSkill's own ``python -m mani_skill.trajectory.replay_trajectory`` unmodified (by actions, or by
env states with ``--use-env-states``): the recorded ``reset_kwargs`` carry the episode's structure
(``options["episode_config"]``) and ``reconfigure``, and ``RearrangeCubes-v1`` builds its start from
them. Each ``traj_<i>`` also holds the macro-level annotation ``macro``, with the datasets and
attributes of ``demos.episodes.write_macro_group`` (so ``demos.native.open_demo`` and
``read_macro_group`` read it; the rows are macro steps, M of them) and the family's own:

    states        (M+1, REARRANGE_STATE_DIM) float32  the observation the policy got (the estimate
                                                      of the ``state`` setting) before each step and at the end
    true_states   (M+1, REARRANGE_STATE_DIM) float32  the observation of the ``true`` setting, same instants
    seen, known   (M+1, N) bool      the camera frame of ``states``: cube seen now / position known
    true_supports (M+1, N) int64     the true support codes (``rearrange.Codes``), from the poses
    true_held     (M+1,) int64       the grasped cube, -1 for none
    actions       (M,) int64         macro-action indices (``macro_actions.vocabulary(N, num_places=P)``)
    action_names  (M,) bytes         their names, e.g. b"pick(red)", b"place_at(place2)"
    start_step, end_step, durations (M,) int64  the control steps of each macro step in ``traj_<i>``
    rewards (M,) float32, primitive_success (M,) bool, injected (M,) bool (an injected failure),
    disturbed     (M,) int64         cubes the primitive moved that it should not have
    goal          (MAX_CUBES,) float32  the goal support codes, -1 past the scene's cubes
    attrs: task "rearrange", task_id, quality, success, fail, optimal_plan_length (from the true
           start), seed, backend, episode_config (JSON: the structure, start and goal), failure_reasons
           (JSON), num_cubes N, num_places P, state, perception, camera (JSON: the controller's
           ``camera_metadata()``: the setting and each sensor camera's size, fov and pose)

Qualities as the other tasks' (``demos.episodes``): ``expert`` (``RearrangeExpert``, reading the
observation it is given), ``suboptimal`` (the expert, but before each macro step with probability
``detour_prob`` a uniformly random macro-action instead) and ``random`` (uniform macro-actions,
inapplicable ones included, until success or the limit).

robosuite (``backend="robosuite"``): the same episodes, behaviours and ``macro`` group (its
``camera`` attribute then holds the setting and the perception cameras' names, image size,
intrinsics and ``cam_to_table``), in robosuite's ``demo.hdf5`` (``NAME.hdf5``), recorded by the
controller's ``record=True`` path (``robosuite_dthrl.recording.RearrangeRecorder``): each
``data/demo_<i>`` also holds that recorder's ``rearrange`` group (docs/rearrange.md,
"Demonstrations (robosuite)"), and robosuite's own playback replays it.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Optional

import gymnasium as gym
import h5py
import numpy as np

from demos.episodes import EpisodeJob, RecordedEpisode, check_quality_mix, quality_jobs
from demos.native import NATIVE_SUFFIX, DemoFileError, finalize, refuse_existing, write_tree
from policies.core.controller import injected_failures
from policies.core.rearrange import get_rearrange_task
from policies.core.rearrange_expert import RearrangeExpert
from policies.core.rearrange_observation import MAX_CUBES, read_observation
from policies.data.dataset import QUALITIES

DEMO_BACKENDS = ("maniskill", "robosuite")
"""The simulators whose native formats a rearrangement demo is written in (``demos.native.NATIVE_SUFFIX``)."""
TRAINING_SIZES = (3, 4, 5, 6)
"""N of the training demonstrations (issue 49 item 5); any size of the family records."""


@dataclass(frozen=True)
class RearrangeDemoSpec:
    """What to collect (everything the file's content depends on).

    Attributes:
        num_cubes, num_places: the scene (``rearrange.get_rearrange_task``; P by default from N).
        episodes: how many; episode ``i`` has simulator seed ``seed + i`` and random stream
            ``default_rng([seed, i])``; its quality comes from a seeded shuffle of the mix.
        expert_fraction, suboptimal_fraction: shares of ``expert`` and ``suboptimal`` episodes,
            the rest ``random``; ``detour_prob``: the suboptimal episodes' detour probability.
        state, perception: the observation setting (``rearrange_observation``): "camera" (the
            family's default, and ``dthrl collect``'s) or "true" (this spec's default, a reference);
            the true state is recorded beside the observation either way.
        failure_rate: injected grasp and placement failures (``controller.injected_failures``).
        structure: a structure file or dict every episode starts from (None: sampled per seed).
        backend: "maniskill" (a ``.h5`` trajectory file) or "robosuite" (a ``demo.hdf5``-layout ``.hdf5``).
    """

    num_cubes: int = 3
    num_places: Optional[int] = None
    episodes: int = 10
    expert_fraction: float = 0.05
    suboptimal_fraction: float = 0.25
    detour_prob: float = 0.3
    seed: int = 0
    state: str = "true"
    perception: str = "camera"
    failure_rate: float = 0.0
    structure: Any = None
    backend: str = "maniskill"

    def __post_init__(self):
        get_rearrange_task(self.num_cubes, self.num_places)  # validates the sizes (one-line errors)
        if self.backend not in DEMO_BACKENDS:
            raise ValueError(f"rearrangement demos record in a simulator's native format ({', '.join(DEMO_BACKENDS)}), "
                             f"got backend {self.backend!r}")
        check_quality_mix(self.episodes, self.expert_fraction, self.suboptimal_fraction,
                          detour_prob=self.detour_prob, failure_rate=self.failure_rate)

    def qualities(self) -> list[str]:
        """The quality label of each episode: the mix in a seeded random order (``CollectionSpec``'s rule)."""
        return [job.quality for job in self.jobs()]

    def jobs(self) -> list[EpisodeJob]:
        return quality_jobs(self.episodes, self.expert_fraction, self.suboptimal_fraction, self.seed)

    def env_kwargs(self) -> dict:
        """``gym.make("DTHRL-Rearrange-v0", **env_kwargs)`` of the recording env."""
        kwargs = dict(backend=self.backend, num_cubes=self.num_cubes, num_places=self.num_places, state=self.state,
                      perception=self.perception, structure=self.structure, record=True)
        if self.failure_rate:
            kwargs["failure_probs"] = injected_failures(self.failure_rate)
        return kwargs

    def describe(self) -> str:
        return (f"{self.episodes} rearrange episodes at {self.num_cubes} cubes: {self.expert_fraction:.0%} expert, "
                f"{self.suboptimal_fraction:.0%} suboptimal (detour probability {self.detour_prob}), rest random; "
                f"state {self.state}, perception {self.perception}; seeds {self.seed}..{self.seed + self.episodes - 1}"
                + (f"; grasps and placements fail at {self.failure_rate:.0%} (injected)" if self.failure_rate else ""))


@dataclass(frozen=True)
class RearrangeBehaviour:
    """How a rearrangement episode's macro-actions are chosen (module docstring)."""

    detour_prob: float = 0.3

    def choose(self, quality: str, expert: RearrangeExpert, obs: np.ndarray, num_actions: int,
               rng: np.random.Generator) -> int:
        random_action = int(rng.integers(num_actions))
        if quality == "random" or (quality == "suboptimal" and rng.random() < self.detour_prob):
            return random_action  # the expert is not asked: its memory keeps only what it commanded
        action = expert.act(obs)
        return random_action if action is None else int(action)  # None: it believes the goal reached


@dataclass
class RearrangeDemoEpisode(RecordedEpisode):
    """A recorded rearrangement episode: native arrays and metadata, the macro-level annotation
    as a plain dict of the ``macro`` group's datasets and attributes (module docstring)."""

    macro_group: dict = field(default_factory=dict)
    macro_attrs: dict = field(default_factory=dict)


def run_rearrange_demo_episode(env: gym.Env, job: EpisodeJob, behaviour: RearrangeBehaviour,
                               rng_seed) -> RearrangeDemoEpisode:
    """Run ``job`` in a ``DTHRL-Rearrange-v0`` env made with ``record=True`` and return its recording."""
    if job.quality not in QUALITIES:
        raise ValueError(f"unknown quality {job.quality!r}; one of {QUALITIES}")
    rng = np.random.default_rng(list(rng_seed))
    options = {"episode_config": job.episode_config} if job.episode_config is not None else None
    obs, info = env.reset(seed=job.seed, options=options)
    base = env.unwrapped
    controller, task = base.controller, base.task
    recorder = controller.recorder
    expert = RearrangeExpert()
    frames = {"states": [], "true_states": [], "seen": [], "known": [], "true_supports": [], "true_held": []}

    def snapshot(observation: np.ndarray) -> None:
        frame = read_observation(observation)
        truth = controller.symbolic()
        frames["states"].append(np.asarray(observation, np.float32))
        frames["true_states"].append(np.asarray(controller.true_state(), np.float32))
        frames["seen"].append(frame.seen.astype(bool))
        frames["known"].append(frame.known.astype(bool))
        frames["true_supports"].append(np.asarray(truth.supports, np.int64))
        frames["true_held"].append(int(truth.held))

    snapshot(obs)
    steps = {k: [] for k in ("actions", "action_names", "start_step", "durations", "rewards", "primitive_success",
                             "injected", "disturbed")}
    reasons: list[str] = []
    optimal = info["optimal_plan_length"]
    terminated = truncated = False
    success = fail = False
    while not (terminated or truncated):
        action = behaviour.choose(job.quality, expert, obs, task.num_actions, rng)
        steps["start_step"].append(recorder.num_steps)
        obs, reward, terminated, truncated, info = env.step(action)
        snapshot(obs)
        steps["actions"].append(action)
        steps["action_names"].append(info["macro_action"].encode())
        steps["durations"].append(info["duration"])
        steps["rewards"].append(reward)
        steps["primitive_success"].append(info["primitive_success"])
        steps["injected"].append(info["injected"])
        steps["disturbed"].append(len(info["disturbed"]))
        reasons.append(info["failure_reason"] or "")
        success, fail = bool(info["success"]), bool(info["fail"])
    if recorder.num_steps == 0:
        # Every macro-action was inapplicable (0 control steps): ManiSkill's tools skip or break on
        # empty trajectories, so hold still for one step (as demos.episodes.run_episode).
        controller.hold(1)
    native, meta = recorder.take(truncated_at_end=bool(truncated))
    start = np.array(steps["start_step"], dtype=np.int64)
    durations = np.array(steps["durations"], dtype=np.int64)
    goal = np.full(MAX_CUBES, -1.0, np.float32)
    goal[: task.num_cubes] = controller.goal
    group = {
        **{k: np.stack(v) for k, v in frames.items() if k != "true_held"},
        "true_held": np.array(frames["true_held"], dtype=np.int64),
        "actions": np.array(steps["actions"], dtype=np.int64),
        "action_names": np.array(steps["action_names"], dtype="S"),
        "start_step": start, "end_step": start + durations, "durations": durations,
        "rewards": np.array(steps["rewards"], dtype=np.float32),
        "primitive_success": np.array(steps["primitive_success"], dtype=bool),
        "injected": np.array(steps["injected"], dtype=bool),
        "disturbed": np.array(steps["disturbed"], dtype=np.int64),
        "goal": goal,
    }
    camera = camera_metadata(controller)
    attrs = {
        "task": task.name, "task_id": task.task_id, "quality": job.quality, "success": success, "fail": fail,
        "optimal_plan_length": -1 if optimal is None else int(optimal), "seed": int(job.seed),
        "backend": controller.backend, "episode_config": json.dumps(controller.episode_config.to_dict()),
        "failure_reasons": json.dumps(reasons), "num_cubes": task.num_cubes, "num_places": task.num_places,
        "state": camera.get("state", ""), "perception": camera.get("perception", ""), "camera": json.dumps(camera),
    }
    return RearrangeDemoEpisode(job.index, native, meta, None, dict(job.source), group, attrs)


def camera_metadata(controller) -> dict:
    """The ``camera`` attribute's content (JSON-ready): ManiSkill's ``camera_metadata()``, or for
    robosuite the setting and its perception cameras (``names``, ``size`` px, ``intrinsic`` (C, 3, 3),
    ``cam_to_table`` (C, 4, 4); the same as the ``rearrange/camera`` group)."""
    if hasattr(controller, "camera_metadata"):
        return controller.camera_metadata()
    cameras = {k: np.asarray(v).tolist() for k, v in controller.perception_camera_metadata().items()}
    cameras["names"] = [n.decode() if isinstance(n, bytes) else str(n) for n in cameras.get("names", [])]
    return {"state": controller.state_setting, "perception": controller.observation_perception, "cameras": cameras}


def write_rearrange_part(parts_dir: str, rec: RearrangeDemoEpisode) -> str:
    """Store one finished episode as a part file (``demos.native``'s layout: ``native``, its
    metadata, ``macro``), atomically; return its path."""
    path = os.path.join(parts_dir, f"ep_{rec.index:06d}.h5")
    with h5py.File(path + ".tmp", "w") as f:
        write_tree(f.create_group("native"), rec.native)
        f.attrs["native_meta"] = json.dumps(rec.native_meta)
        f.attrs["source"] = json.dumps(rec.source)
        macro = f.create_group("macro")
        write_tree(macro, rec.macro_group)
        for key, value in rec.macro_attrs.items():
            macro.attrs[key] = value
    os.replace(path + ".tmp", path)
    return path


@dataclass
class RearrangeCollectReport:
    """Summary of a finished rearrangement collection."""

    out: str
    episodes: int
    success_rate: float
    qualities: dict[str, int]
    success_by_quality: dict[str, float]
    seconds: float
    episodes_per_second: float

    def to_dict(self) -> dict:
        return asdict(self)


def collect_rearrange(spec: RearrangeDemoSpec, out: str, overwrite: bool = False,
                      progress: bool = False) -> RearrangeCollectReport:
    """Record ``spec`` in one process into the native file ``out`` of ``spec.backend`` (ManiSkill:
    ``.h5`` with its ``.json``; robosuite: ``.hdf5``), through per-episode part files in
    ``OUT.parts/`` assembled atomically at the end."""
    from tqdm import tqdm

    suffix = NATIVE_SUFFIX[spec.backend]
    if not out.endswith(suffix):
        raise ValueError(f"{spec.backend} demo files end in {suffix}: got {out}")
    refuse_existing(out, overwrite)
    parts_dir = out + ".parts"
    if os.path.exists(parts_dir):
        raise DemoFileError(f"{parts_dir} holds an interrupted run; delete the folder and start again")
    # the env first: a bad structure file or size is refused before anything is written
    env = gym.make("DTHRL-Rearrange-v0", disable_env_checker=True, **spec.env_kwargs())
    try:
        os.makedirs(parts_dir)
    except BaseException:
        env.close()
        raise
    behaviour = RearrangeBehaviour(spec.detour_prob)
    start = time.perf_counter()
    parts, outcomes = [], []
    try:
        file_meta = env.unwrapped.controller.recorder.file_metadata()
        for job in tqdm(spec.jobs(), desc=f"collect rearrange/{spec.backend}", unit="ep", disable=not progress):
            rec = run_rearrange_demo_episode(env, job, behaviour, (spec.seed, job.index))
            parts.append(write_rearrange_part(parts_dir, rec))
            outcomes.append((job.quality, bool(rec.macro_attrs["success"])))
        collection = {"kind": "collect-rearrange", **{k: v for k, v in asdict(spec).items() if k != "structure"},
                      "description": spec.describe()}
        finalize(spec.backend, out, parts, file_meta, collection)
    finally:
        env.close()
    shutil.rmtree(parts_dir)
    seconds = time.perf_counter() - start
    counts = {q: sum(1 for qq, _ in outcomes if qq == q) for q in QUALITIES}
    return RearrangeCollectReport(
        out=out, episodes=len(outcomes), success_rate=float(np.mean([s for _, s in outcomes])),
        qualities={q: n for q, n in counts.items() if n},
        success_by_quality={q: float(np.mean([s for qq, s in outcomes if qq == q])) for q in QUALITIES if counts[q]},
        seconds=seconds, episodes_per_second=len(outcomes) / max(seconds, 1e-9))
