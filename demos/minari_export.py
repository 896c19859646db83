"""The macro-level training dataset as Minari datasets (Farama's offline-RL format).

    dthrl export minari runs/datasets/maniskill.h5 --out runs/minari [--id dthrl/maniskill-v0] [--overwrite]

    MINARI_DATASETS_PATH=runs/minari python -c "import minari; ds = minari.load_dataset('dthrl/stack/maniskill-v0')"

One Minari dataset per task and scene in the source dataset, because a Minari dataset has one
environment (``recover_environment()``) and one pair of spaces: ``NAMESPACE/TASK/NAME-vN``, e.g.
``dthrl/stack/maniskill-v0`` holding the 3-cube stacking episodes with the env spec of
``DTHRL-Stack-v0`` and ``dthrl/sort/maniskill-v0`` the sorting ones with ``DTHRL-Sort-v0``; other
scenes add their size and start to the task part (``dthrl/stack5-towers/maniskill-v0``: 5 cubes
starting in towers, the env spec's kwargs ``num_cubes=5, initial_towers=True``). An episode
started in towers when a cube rests on another in its first state (``MacroEpisode.initial_towers``).
``dataset_id`` gives ``(NAMESPACE/)NAME(-vN)``; the namespace defaults to ``dthrl``, the name to the file's stem, the version to 0.

Per episode of T macro steps (Minari's own conventions, as its DataCollector writes them):

    observations   (T+1, D) float32   abstract states before every macro-action and at the end: the 66-float
                                      vector (policies.core.state) or the object-centric state
                                      (policies.core.objects, D = 349), as in the source dataset
    actions        (T,) int64         macro-action index, Discrete(3N + 1) for N cubes (metadata dthrl_action_names)
    rewards        (T,) float32       1.0 on the step the task succeeds, else 0
    terminations   (T,) bool          True only on the last step of a successful episode
    truncations    (T,) bool          True only on the last step of an unsuccessful one (the macro-step limit)
    infos/duration (T+1,) int32       control steps each macro-action took (row 0 is the reset: 0)
    infos/low_level_steps (T+1,) int64  control steps so far
    infos/macro_steps (T+1,) int64    macro steps so far
    infos/primitive_success (T+1,) bool  whether the primitive achieved its effect (row 0: False)
    infos/success  (T+1,) bool        task success after the step (only the last row can be True)
    episode metadata (``ds.storage.get_episode_metadata(ids)``): seed, task, task_id, goal (24,) or (6,) codes,
        quality, success, optimal_plan_length, backend, duration (control steps in all), source_index

Dataset metadata (``ds.storage.metadata``): Minari's own keys (author, description, env_spec,
requirements, ...) and ``dthrl_*`` ones: the source file's name and SHA-256, its format, the code
version, the scene (num_cubes, initial_towers), the action names, the state layout and its slices,
the quality and backend counts.

Minari is an optional extra (``pip install 'dthrl[minari]'``); it is imported only here.
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import subprocess
import warnings
from collections import Counter
from typing import Optional

import gymnasium as gym
import numpy as np

import policies
from policies.core import objects
from policies.core.geometry import NUM_CUBES
from policies.core.macro_actions import vocabulary
from policies.core.state import STATE_BOUND, STATE_DIM, STATE_SLICES
from policies.core.tasks import TaskSpec, task_size_kwargs
from policies.data.dataset import FORMAT, VERSION, MacroEpisode, file_sha256, load_dataset

INSTALL_HINT = "Minari export needs minari: pip install 'dthrl[minari]' (or pip install 'minari==0.5.3' 'numpy<2')"
DEFAULT_NAMESPACE = "dthrl"
AUTHOR = "DT-HRL"
ALGORITHM = "dthrl collect: the planner's expert, the expert with detours (suboptimal), uniform random macro-actions"
_ID_RE = re.compile(r"^(?:(?P<namespace>[-\w][-\w/]*[-\w])/)?(?P<name>[-\w]+?)(?:-v(?P<version>\d+))?$")


def minari_ids(dataset_path: str, tasks, dataset_id: Optional[str] = None) -> dict[str, str]:
    """The Minari dataset id of each task (or scene name, ``scene_name``): ``NAMESPACE/TASK/NAME-vN`` from ``dataset_id``
    (``(NAMESPACE/)NAME(-vN)``; by default ``dthrl/<file stem>-v0``)."""
    if dataset_id is None:
        stem = os.path.splitext(os.path.basename(dataset_path))[0]
        dataset_id = re.sub(r"[^-\w]+", "-", stem).strip("-") or "dataset"
    match = _ID_RE.fullmatch(dataset_id)
    if not match:
        raise ValueError(f"malformed Minari dataset id {dataset_id!r}: expected (namespace/)name(-vN), e.g. dthrl/maniskill-v0")
    namespace = match["namespace"] or DEFAULT_NAMESPACE
    version = int(match["version"] or 0)
    return {task: f"{namespace}/{task}/{match['name']}-v{version}" for task in tasks}


def code_version() -> str:
    """``dthrl <version>``, plus the git commit when the package runs from a checkout."""
    version = f"dthrl {policies.__version__}"
    try:
        root = os.path.dirname(os.path.dirname(os.path.abspath(policies.__file__)))
        out = subprocess.run(["git", "-C", root, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        if out.returncode == 0 and out.stdout.strip():
            version += f" (git {out.stdout.strip()[:12]})"
    except (OSError, subprocess.SubprocessError):
        pass
    return version


class _SpecOnlyEnv(gym.Env):
    """Hands Minari an env spec and the spaces without building the environment: passing the id
    instead would make Minari call ``gym.make``, which starts a simulator."""

    def __init__(self, spec, observation_space, action_space):
        self.spec, self.observation_space, self.action_space = spec, observation_space, action_space


def _episode_buffer(minari, episode: MacroEpisode, index: int):
    n = episode.length
    last = np.arange(n) == n - 1
    durations = np.asarray(episode.durations, np.int32)
    zero = np.zeros(1, np.int32)
    return minari.data_collector.EpisodeBuffer(
        id=index,
        seed=int(episode.seed),
        observations=np.asarray(episode.states, np.float32),
        actions=np.asarray(episode.actions, np.int64),
        rewards=np.asarray(episode.rewards, np.float32),
        terminations=last & bool(episode.success),
        truncations=last & (not episode.success),
        infos={
            "duration": np.concatenate([zero, durations]),
            "low_level_steps": np.concatenate([zero, np.cumsum(durations)]).astype(np.int64),
            "macro_steps": np.arange(n + 1, dtype=np.int64),
            "primitive_success": np.concatenate([[False], np.asarray(episode.primitive_success, bool)]),
            "success": np.concatenate([np.zeros(n, bool), [bool(episode.success)]]),
        },
    )


def _episode_metadata(episode: MacroEpisode, source_index: int) -> dict:
    return {
        "task": episode.task, "task_id": int(episode.task_id), "goal": np.asarray(episode.goal, np.float32),
        "quality": episode.quality, "success": bool(episode.success), "optimal_plan_length": int(episode.optimal_plan_length),
        "backend": episode.backend, "duration": int(np.sum(episode.durations)), "source_index": int(source_index),
    }


def scene_name(task: TaskSpec) -> str:
    """The task part of a Minari id: ``stack`` for the default scene, else e.g. ``stack5``,
    ``sort4-towers``, ``stack3-objects`` (the 3-cube scene in the object-centric state)."""
    if not task_size_kwargs(task):
        return task.name
    layout = "-objects" if task.num_cubes == NUM_CUBES and task.state_layout == "objects" else ""
    return f"{task.name}{task.num_cubes}{'-towers' if task.initial_towers else ''}{layout}"


def _scene_words(task: TaskSpec) -> str:
    extra = task_size_kwargs(task)
    return ", " + ", ".join(f"{k}={v!r}" for k, v in extra.items()) if extra else ""


def _state_words(task: TaskSpec) -> str:
    if task.state_layout == "vector":
        return f"the {STATE_DIM}-float abstract state (task one-hot [0:2], goal [42:66])"
    return (f"the {objects.OBJECT_STATE_DIM}-float object-centric state ({task.num_cubes} of {objects.MAX_CUBES} cube tokens and "
            f"slot tokens present, the goal per cube; policies.core.objects)")


def _state_slices(task: TaskSpec) -> dict:
    """Where each field lies in the state: the vector's named slices, or the object layout's
    header fields and the first cube and slot token's fields (the others follow at fixed strides)."""
    if task.state_layout == "vector":
        return {k: [s.start, s.stop] for k, s in STATE_SLICES.items()}
    out = {f"header/{k}": [s.start, s.stop] for k, s in objects.HEADER_FIELDS.items()}
    out.update({f"cube0/{k}": [objects.CUBES_START + s.start, objects.CUBES_START + s.stop] for k, s in objects.CUBE_FIELDS.items()})
    out.update({f"slot0/{k}": [objects.SLOTS_START + s.start, objects.SLOTS_START + s.stop] for k, s in objects.SLOT_FIELDS.items()})
    out["cube_token_stride"], out["slot_token_stride"] = objects.CUBE_TOKEN_DIM, objects.SLOT_TOKEN_DIM
    return out


def _env_spec(task: TaskSpec, backends: list[str]):
    """The registered spec of the task's hierarchical env with the scene's kwargs; with one
    backend in the data, that backend is named in its kwargs (``recover_environment(backend=...)``
    overrides it)."""
    spec = gym.spec(task.gym_id)
    kwargs = dict(spec.kwargs)
    kwargs["backend"] = backends[0] if len(backends) == 1 else "maniskill"
    kwargs.update(task_size_kwargs(task))
    return dataclasses.replace(spec, kwargs=kwargs)


def export_minari(dataset_path: str, out_dir: str, dataset_id: Optional[str] = None, overwrite: bool = False) -> dict:
    """Write the training dataset ``dataset_path`` as one Minari dataset per task under ``out_dir``
    (the folder ``MINARI_DATASETS_PATH`` names when loading).

    Args:
        dataset_path: a training dataset (``dthrl convert dataset``).
        out_dir: the Minari datasets root; created if missing.
        dataset_id: ``(NAMESPACE/)NAME(-vN)``; each task's dataset is ``NAMESPACE/TASK/NAME-vN``.
        overwrite: replace existing Minari datasets of those ids (otherwise refused).

    Returns:
        A summary: source, its SHA-256, out_dir, ids, and per id its task, episodes, steps,
        success rate, quality counts and env id; ``load`` says how to load the first one.

    Raises:
        ValueError: minari is not installed, the id is malformed, a dataset of that id exists
            (without ``overwrite``), or a macro-action is outside the action space (states outside
            the observation space only warn, as Minari's DataCollector does).
        policies.data.dataset.DatasetError: the file is not a training dataset.
    """
    try:
        import minari
        import minari.data_collector
    except ImportError:
        raise ValueError(INSTALL_HINT) from None

    data = load_dataset(dataset_path)
    episodes = data.episodes()
    groups: dict[str, list[int]] = {}  # scene name (``scene_name``) -> episode indices
    scenes: dict[str, TaskSpec] = {}
    skipped = 0
    for i, e in enumerate(episodes):
        if e.length == 0:
            skipped += 1  # Minari needs at least one step per episode
            continue
        spec = e.scene_task()
        name = scene_name(spec)
        groups.setdefault(name, []).append(i)
        scenes[name] = spec
    if not groups:
        raise ValueError(f"{dataset_path}: no episode with a macro step to export")
    ids = minari_ids(dataset_path, sorted(groups), dataset_id)
    for name, chosen in groups.items():
        actions = np.concatenate([episodes[i].actions for i in chosen])
        if not np.all((actions >= 0) & (actions < scenes[name].num_actions)):
            raise ValueError(f"{dataset_path}: macro-actions outside Discrete({scenes[name].num_actions}) in the {name} episodes")
    outside = sum(int(np.any(np.abs(episodes[i].states) > STATE_BOUND)) for chosen in groups.values() for i in chosen)
    if outside:  # as Minari's DataCollector does: warn, keep the data
        warnings.warn(f"{dataset_path}: {outside} episode(s) with states outside the observation space [-{STATE_BOUND}, {STATE_BOUND}]")

    root = os.path.abspath(out_dir)
    targets = {name: os.path.join(root, *ids[name].split("/")) for name in ids}
    for name, path in targets.items():  # all checked before anything is written
        if os.path.exists(path):
            if not overwrite:
                raise ValueError(f"a Minari dataset {ids[name]} exists in {root}; pass overwrite=True (--overwrite) to replace it")
            if not os.path.isfile(os.path.join(path, "data", "metadata.json")):
                raise ValueError(f"{path} exists and is not a Minari dataset; not replacing it")

    sha = file_sha256(dataset_path)
    version = code_version()
    summary: dict = {"source": dataset_path, "source_sha256": sha, "out_dir": root, "ids": [ids[n] for n in sorted(ids)],
                     "skipped_empty_episodes": skipped,
                     "episodes_outside_observation_space": outside, "datasets": {}}
    written: list[str] = []
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = root
    try:
        os.makedirs(root, exist_ok=True)
        for name in sorted(groups):
            task = scenes[name]
            chosen = [episodes[i] for i in groups[name]]
            backends = sorted({e.backend for e in chosen})
            qualities = dict(Counter(e.quality for e in chosen))
            spec = _env_spec(task, backends)
            observation_space = gym.spaces.Box(-STATE_BOUND, STATE_BOUND, shape=(task.observation_dim,), dtype=np.float32)
            action_space = gym.spaces.Discrete(task.num_actions)
            if os.path.exists(targets[name]):
                shutil.rmtree(targets[name])
            buffers = [_episode_buffer(minari, e, k) for k, e in enumerate(chosen)]
            steps = int(sum(e.length for e in chosen))
            success_rate = float(np.mean([e.success for e in chosen]))
            description = (
                f"DT-HRL {task.name} at the macro level ({spec.id}{_scene_words(task)}), from {os.path.basename(dataset_path)}: "
                f"{len(chosen)} episodes, {steps} macro steps, qualities {qualities}, recorded in {', '.join(backends)}; "
                f"success {success_rate:.1%}. Observations: {_state_words(task)}; actions: Discrete({task.num_actions}) "
                f"(primitive, target) macro-actions; sparse reward 1 on success."
            )
            written.append(targets[name])
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message=r"`(code_permalink|author_email)` is set to None")
                ds = minari.create_dataset_from_buffers(
                    dataset_id=ids[name], buffer=buffers, env=_SpecOnlyEnv(spec, observation_space, action_space),
                    eval_env=spec, algorithm_name=ALGORITHM, author=AUTHOR, description=description,
                    observation_space=observation_space, action_space=action_space,
                    requirements=[f"dthrl=={policies.__version__}"],
                )
            ds.storage.update_episode_metadata([_episode_metadata(episodes[i], i) for i in groups[name]])
            ds.storage.update_metadata({
                "dthrl_source": os.path.basename(dataset_path),
                "dthrl_source_sha256": sha,
                "dthrl_source_format": f"{FORMAT} v{VERSION}",
                "dthrl_source_sources": list(data.sources),
                "dthrl_code_version": version,
                "dthrl_task": task.name,
                "dthrl_num_cubes": task.num_cubes,
                "dthrl_initial_towers": task.initial_towers,
                "dthrl_state_layout": task.state_layout,
                "dthrl_action_names": [m.name for m in vocabulary(task.num_cubes)],
                "dthrl_state_slices": _state_slices(task),
                "dthrl_qualities": qualities,
                "dthrl_backends": backends,
            })
            summary["datasets"][ids[name]] = {
                "task": task.name, "num_cubes": task.num_cubes, "initial_towers": task.initial_towers,
                "env_id": spec.id, "env_kwargs": dict(spec.kwargs), "episodes": len(chosen), "steps": steps,
                "success_rate": success_rate, "qualities": qualities, "backends": backends,
            }
    except BaseException:
        for path in written:  # leave nothing half-written
            shutil.rmtree(path, ignore_errors=True)
        raise
    finally:
        if previous is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous
    summary["load"] = f"MINARI_DATASETS_PATH={root} python -c \"import minari; ds = minari.load_dataset('{summary['ids'][0]}')\""
    return summary
