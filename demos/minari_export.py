"""The macro-level training dataset as Minari datasets (Farama's offline-RL format).

    dthrl export minari runs/datasets/maniskill.h5 --out runs/minari [--id dthrl/maniskill-v0] [--overwrite]

    MINARI_DATASETS_PATH=runs/minari python -c "import minari; ds = minari.load_dataset('dthrl/stack/maniskill-v0')"

One Minari dataset per task in the source dataset, because a Minari dataset has one environment
(``recover_environment()``): ``NAMESPACE/TASK/NAME-vN``, e.g. ``dthrl/stack/maniskill-v0`` holding
the stacking episodes with the env spec of ``DTHRL-Stack-v0`` and ``dthrl/sort/maniskill-v0`` the
sorting ones with ``DTHRL-Sort-v0``. ``dataset_id`` gives ``(NAMESPACE/)NAME(-vN)``; the namespace
defaults to ``dthrl``, the name to the file's stem, the version to 0.

Per episode of T macro steps (Minari's own conventions, as its DataCollector writes them):

    observations   (T+1, 66) float32  abstract states (policies.core.state): before every macro-action and at the end
    actions        (T,) int64         macro-action index, Discrete(10) (metadata dthrl_action_names)
    rewards        (T,) float32       1.0 on the step the task succeeds, else 0
    terminations   (T,) bool          True only on the last step of a successful episode
    truncations    (T,) bool          True only on the last step of an unsuccessful one (the macro-step limit)
    infos/duration (T+1,) int32       control steps each macro-action took (row 0 is the reset: 0)
    infos/low_level_steps (T+1,) int64  control steps so far
    infos/macro_steps (T+1,) int64    macro steps so far
    infos/primitive_success (T+1,) bool  whether the primitive achieved its effect (row 0: False)
    infos/success  (T+1,) bool        task success after the step (only the last row can be True)
    episode metadata (``ds.storage.get_episode_metadata(ids)``): seed, task, task_id, goal (24,),
        quality, success, optimal_plan_length, backend, duration (control steps in all), source_index

Dataset metadata (``ds.storage.metadata``): Minari's own keys (author, description, env_spec,
requirements, ...) and ``dthrl_*`` ones: the source file's name and SHA-256, its format, the code
version, the action names, the state layout, the quality and backend counts.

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
from policies.core.macro_actions import NUM_MACRO_ACTIONS, VOCABULARY
from policies.core.state import STATE_BOUND, STATE_DIM, STATE_SLICES
from policies.core.tasks import get_task
from policies.data.dataset import FORMAT, VERSION, MacroEpisode, file_sha256, load_dataset

INSTALL_HINT = "Minari export needs minari: pip install 'dthrl[minari]' (or pip install 'minari==0.5.3' 'numpy<2')"
DEFAULT_NAMESPACE = "dthrl"
AUTHOR = "DT-HRL"
ALGORITHM = "dthrl collect: the planner's expert, the expert with detours (suboptimal), uniform random macro-actions"
_ID_RE = re.compile(r"^(?:(?P<namespace>[-\w][-\w/]*[-\w])/)?(?P<name>[-\w]+?)(?:-v(?P<version>\d+))?$")


def minari_ids(dataset_path: str, tasks, dataset_id: Optional[str] = None) -> dict[str, str]:
    """The Minari dataset id of each task: ``NAMESPACE/TASK/NAME-vN`` from ``dataset_id``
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


def _env_spec(task: str, backends: list[str]):
    """The registered spec of the task's hierarchical env; with one backend in the data, that
    backend is named in its kwargs (``recover_environment(backend=...)`` overrides it)."""
    spec = gym.spec(get_task(task).gym_id)
    kwargs = dict(spec.kwargs)
    kwargs["backend"] = backends[0] if len(backends) == 1 else "maniskill"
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
    by_task: dict[str, list[int]] = {}
    skipped = 0
    for i, e in enumerate(episodes):
        if e.length == 0:
            skipped += 1  # Minari needs at least one step per episode
            continue
        by_task.setdefault(e.task, []).append(i)
    if not by_task:
        raise ValueError(f"{dataset_path}: no episode with a macro step to export")
    ids = minari_ids(dataset_path, sorted(by_task), dataset_id)
    if not np.all((data.actions >= 0) & (data.actions < NUM_MACRO_ACTIONS)):
        raise ValueError(f"{dataset_path}: macro-actions outside Discrete({NUM_MACRO_ACTIONS})")
    outside = sum(int(np.any(np.abs(episodes[i].states) > STATE_BOUND)) for ids_ in by_task.values() for i in ids_)
    if outside:  # as Minari's DataCollector does: warn, keep the data
        warnings.warn(f"{dataset_path}: {outside} episode(s) with states outside the observation space [-{STATE_BOUND}, {STATE_BOUND}]")

    root = os.path.abspath(out_dir)
    targets = {task: os.path.join(root, *ids[task].split("/")) for task in ids}
    for task, path in targets.items():  # all checked before anything is written
        if os.path.exists(path):
            if not overwrite:
                raise ValueError(f"a Minari dataset {ids[task]} exists in {root}; pass overwrite=True (--overwrite) to replace it")
            if not os.path.isfile(os.path.join(path, "data", "metadata.json")):
                raise ValueError(f"{path} exists and is not a Minari dataset; not replacing it")

    sha = file_sha256(dataset_path)
    version = code_version()
    observation_space = gym.spaces.Box(-STATE_BOUND, STATE_BOUND, shape=(STATE_DIM,), dtype=np.float32)
    action_space = gym.spaces.Discrete(NUM_MACRO_ACTIONS)
    summary: dict = {"source": dataset_path, "source_sha256": sha, "out_dir": root, "ids": [ids[t] for t in sorted(ids)],
                     "skipped_empty_episodes": skipped,
                     "episodes_outside_observation_space": outside, "datasets": {}}
    written: list[str] = []
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = root
    try:
        os.makedirs(root, exist_ok=True)
        for task in sorted(by_task):
            chosen = [episodes[i] for i in by_task[task]]
            backends = sorted({e.backend for e in chosen})
            qualities = dict(Counter(e.quality for e in chosen))
            spec = _env_spec(task, backends)
            if os.path.exists(targets[task]):
                shutil.rmtree(targets[task])
            buffers = [_episode_buffer(minari, e, k) for k, e in enumerate(chosen)]
            steps = int(sum(e.length for e in chosen))
            success_rate = float(np.mean([e.success for e in chosen]))
            description = (
                f"DT-HRL {task} at the macro level ({spec.id}), from {os.path.basename(dataset_path)}: {len(chosen)} episodes, "
                f"{steps} macro steps, qualities {qualities}, recorded in {', '.join(backends)}; success {success_rate:.1%}. "
                f"Observations: the {STATE_DIM}-float abstract state (task one-hot [0:2], goal [42:66]); actions: "
                f"Discrete({NUM_MACRO_ACTIONS}) (primitive, target) macro-actions; sparse reward 1 on success."
            )
            written.append(targets[task])
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message=r"`(code_permalink|author_email)` is set to None")
                ds = minari.create_dataset_from_buffers(
                    dataset_id=ids[task], buffer=buffers, env=_SpecOnlyEnv(spec, observation_space, action_space),
                    eval_env=spec, algorithm_name=ALGORITHM, author=AUTHOR, description=description,
                    observation_space=observation_space, action_space=action_space,
                    requirements=[f"dthrl=={policies.__version__}"],
                )
            ds.storage.update_episode_metadata([_episode_metadata(episodes[i], i) for i in by_task[task]])
            ds.storage.update_metadata({
                "dthrl_source": os.path.basename(dataset_path),
                "dthrl_source_sha256": sha,
                "dthrl_source_format": f"{FORMAT} v{VERSION}",
                "dthrl_source_sources": list(data.sources),
                "dthrl_code_version": version,
                "dthrl_task": task,
                "dthrl_action_names": [m.name for m in VOCABULARY],
                "dthrl_state_slices": {k: [s.start, s.stop] for k, s in STATE_SLICES.items()},
                "dthrl_qualities": qualities,
                "dthrl_backends": backends,
            })
            summary["datasets"][ids[task]] = {
                "task": task, "env_id": spec.id, "episodes": len(chosen), "steps": steps,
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
