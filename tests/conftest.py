"""Shared fixtures. Simulator-backed controllers are created once per module: SAPIEN scenes are
cheap to reset but take about a second to build.

Markers: ``sim`` for a test that starts a simulator (``pytest -m "not sim"`` is the fast suite),
``slow`` for one that takes more than about 30 s. A test without ``sim`` that makes a primitive
controller fails, naming the marker it lacks, as does one that is the first to need a module- or
session-scoped fixture that makes one.

Torch runs one intra-op thread in every test process (and in the processes the tests start, which
inherit ``OMP_NUM_THREADS``) unless the environment sets another count: the tests' networks are tiny,
and a second thread mostly waits for its share of each small operation. On the shared 2-core machine
a BC step of the 32-wide MLP took 26 ms at 2 threads against 0.6 ms at 1. ``make test`` runs two
such processes on the two cores.

Local worker pools start by ``forkserver`` here (``policies.core.executor.WORKER_START_ENV``), not by
``spawn`` as in the commands: ``pytest tests/test_bc_and_hac.py -k two_actors`` took 11.2 s of CPU
against 18.6 s with spawn (whole process tree; 2-core AMD EPYC at load 6.8).
"""

import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before anything here imports torch
# local worker pools fork from one server that imported torch once, instead of a fresh interpreter
# each (about 2 s of CPU apiece); test_executor checks both ways
os.environ.setdefault("DTHRL_WORKER_START", "forkserver")
if "torch" in sys.modules:  # imported before this file (by a plugin): the variable came too late for it
    sys.modules["torch"].set_num_threads(int(os.environ["OMP_NUM_THREADS"]))

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from policies.core import geometry as g  # noqa: E402
from policies.core.tasks import EpisodeConfig  # noqa: E402


def load_script(name: str):
    """``scripts/<name>.py`` as a module (the scripts are not a package), registered in
    ``sys.modules`` so that its dataclasses find their module."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, os.path.join(os.path.dirname(__file__), "..", "scripts", f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _refuse_simulator(*args, **kwargs):
    raise AssertionError("this test starts a simulator: mark it @pytest.mark.sim")


def _refuse_simulators(patch: pytest.MonkeyPatch) -> None:
    from policies.core import controller

    for name in controller.SIMULATORS:
        patch.setitem(controller.BACKENDS, name, "tests.conftest:_refuse_simulator")


@pytest.fixture(autouse=True)
def _simulators_only_in_sim_tests(request, monkeypatch):
    if request.node.get_closest_marker("sim") is None:
        _refuse_simulators(monkeypatch)


@pytest.hookimpl(wrapper=True)
def pytest_fixture_setup(fixturedef, request):
    """A module- or session-scoped fixture is set up before the autouse one above: one that a test
    without ``sim`` is the first to need is refused a simulator too (test_reproduce's ``tiny_dataset``,
    collected in ManiSkill, was made so in a not-sim test)."""
    item = getattr(request, "_pyfuncitem", None)
    if fixturedef.scope == "function" or item is None or item.get_closest_marker("sim") is not None:
        return (yield)
    with pytest.MonkeyPatch.context() as patch:
        _refuse_simulators(patch)
        return (yield)


def controller_fixture(backend: str, task: str):
    """A module-scoped fixture holding one primitive controller of ``backend`` for ``task``."""

    @pytest.fixture(scope="module")
    def fixture():  # a test using it must be marked sim
        from policies.core.controller import make_controller

        c = make_controller(backend, task)
        yield c
        c.close()

    return fixture


stack_controller = controller_fixture("maniskill", "stack")
sort_controller = controller_fixture("maniskill", "sort")
rs_stack = controller_fixture("robosuite", "stack")
rs_sort = controller_fixture("robosuite", "sort")


def table_xyz(*xy):
    """(n, 3) cube centres resting on the table at the given xy."""
    return np.array([[x, y, g.CUBE_HALF_SIZE] for x, y in xy])


SPREAD_XY = ((-0.15, -0.15), (-0.15, 0.0), (-0.15, 0.15))


def stack_config(order=(0, 1, 2), cube_xyz=None, yaw=(0.0, 0.3, -0.4)) -> EpisodeConfig:
    xyz = table_xyz(*SPREAD_XY) if cube_xyz is None else np.asarray(cube_xyz, float)
    return EpisodeConfig("stack", xyz, np.asarray(yaw, float), np.zeros(3, np.int64), np.asarray(order))


def sort_config(slots=(1, 2, 3), cube_xyz=None, yaw=(0.2, -0.1, 0.5)) -> EpisodeConfig:
    xyz = table_xyz(*SPREAD_XY) if cube_xyz is None else np.asarray(cube_xyz, float)
    return EpisodeConfig("sort", xyz, np.asarray(yaw, float), np.asarray(slots, np.int64))


def tower_xyz(order, x=-0.12, y=0.05):
    """Cube centres of a tower with ``order`` bottom to top."""
    xyz = np.zeros((3, 3))
    for level, cube in enumerate(order):
        xyz[cube] = [x, y, g.CUBE_HALF_SIZE * (1 + 2 * level)]
    return xyz


def in_slot_xyz(slot):
    sx, sy = g.SLOT_XY[slot]
    return [sx, sy, g.CONTAINER_FLOOR_THICKNESS + g.CUBE_HALF_SIZE]


def state_with(state, held=None, cube=None, xyz=None):
    """A copy of abstract ``state`` with cube ``held`` in the gripper and/or ``cube`` moved to ``xyz``."""
    from policies.core.state import STATE_SLICES

    out = state.copy()
    robot = out[STATE_SLICES["robot"]]
    robot[4:] = 0.0
    if held is not None:
        robot[4 + held] = 1.0
    out[STATE_SLICES["robot"]] = robot
    if cube is not None:
        cubes = out[STATE_SLICES["cubes"]].reshape(3, 5)
        cubes[cube, :3] = xyz
        out[STATE_SLICES["cubes"]] = cubes.reshape(-1)
    return out


def macro_episode(length, success, quality, seed, action=0):
    """A hand-made stacking episode of ``length`` macro steps that always takes ``action``."""
    from policies.core.state import STATE_DIM
    from policies.data.dataset import MacroEpisode

    states = np.zeros((length + 1, STATE_DIM), np.float32)
    states[:, 0] = 1.0  # task one-hot: stack
    states[:, 2] = np.arange(length + 1)  # something that tells the steps apart
    actions = np.full(length, action, np.int64)
    rewards = np.zeros(length, np.float32)
    rewards[-1] = float(success)
    return MacroEpisode("stack", 0, states, actions, np.full(length, 40, np.int32), rewards, np.ones(length, bool),
                        quality, success, 4, seed, "maniskill")


def rollout_episode(task: str, spec, states: list, actions: list, seed: int, quality: str):
    """The MacroEpisode of a symbolic rollout of ``spec`` (``states``: M + 1 abstract states,
    ``actions``: M macro-actions) from the scene of ``seed``: reward 1 on a final success, 40 control
    steps per macro step, the optimal plan length from its first state."""
    from policies.data.dataset import MacroEpisode

    m = len(actions)
    success = spec.is_success(states[-1])
    rewards = np.zeros(m, np.float32)
    rewards[-1] = float(success)
    return MacroEpisode(task, spec.task_id, np.stack(states).astype(np.float32), np.array(actions), np.full(m, 40),
                        rewards, np.ones(m, bool), quality, success, spec.optimal_plan_length(states[0]), seed,
                        "maniskill")  # (the file format names a simulator)


@pytest.fixture
def tiny_macro_dataset(tmp_path):
    """A training dataset of four hand-made episodes (no simulator): actions 1-4, one failure."""
    from policies.data.dataset import write_dataset

    eps = [macro_episode(4, True, "expert", 0, action=1), macro_episode(9, True, "suboptimal", 1, action=2),
           macro_episode(6, False, "random", 2, action=3), macro_episode(5, True, "suboptimal", 3, action=4)]
    path = str(tmp_path / "tiny.h5")
    write_dataset(path, eps)
    return path


# ---- the rearrangement family's camera state against the truth (both simulators' demo tests) ----

SEEN_POSITION_TOL_M = 7.5e-3
"""A cube the camera sees: its estimated position against the truth. Measured at N = 3, seed 0,
state "camera": at most 5.0 mm in ManiSkill (4.9 mm in robosuite) over the episode's 9 frames."""
HIDDEN_OFFSET_M = 0.02
"""A cube the camera does not see (inside a tower, or held) is at least this far from the truth in
the estimate at some frame of that episode (its last-seen or unknown position)."""


def check_estimate_against_truth(observed: np.ndarray, true: np.ndarray, num_cubes: int) -> None:
    """The camera's observation against the true one, frame by frame ((M+1, 629) each): seen cubes
    agree within ``SEEN_POSITION_TOL_M``; some cube is hidden at some frame, and there the two
    observations differ (the estimate marks it unseen and has it elsewhere, or unknown)."""
    from policies.core.rearrange_observation import read_observation

    hidden_frames = 0
    for k, (o, t) in enumerate(zip(observed, true)):
        est, truth = read_observation(o), read_observation(t)
        assert est.num_cubes == truth.num_cubes == num_cubes and est.goal == truth.goal, f"frame {k}"
        assert truth.seen.all() and truth.known.all(), f"frame {k}: the true setting sees every cube"
        error = np.linalg.norm(est.pos - truth.pos, axis=1)
        assert (error[est.seen] <= SEEN_POSITION_TOL_M).all(), f"frame {k}: seen cubes off by {error[est.seen]} m"
        hidden = ~est.seen
        if hidden.any():
            assert not np.array_equal(o, t), f"frame {k}: a hidden cube, yet the observations are equal"
            hidden_frames += bool(((error > HIDDEN_OFFSET_M) | ~est.known)[hidden].any())
    assert hidden_frames > 0, "no frame where the camera's estimate of a hidden cube differs from the truth"


def load_robosuite_playback_episode(env, grp) -> None:
    """robosuite's playback script's episode set-up for demo group ``grp`` of a ``demo.hdf5``:
    reset, rebuild from its ``model_file``, reset the sim."""
    env.reset()
    env.reset_from_xml_string(env.edit_model_xml(grp.attrs["model_file"]))
    env.sim.reset()


def replay_robosuite_actions(env, grp) -> float:
    """robosuite's playback by actions: from ``grp``'s first state, every recorded action; returns
    the largest deviation of the flattened sim state from the recorded one after each step."""
    states = grp["states"][()]
    following = np.vstack([states[1:], grp["final_state"][()][None]])
    load_robosuite_playback_episode(env, grp)
    env.sim.set_state_from_flattened(states[0])
    env.sim.forward()
    error = 0.0
    for action, expected in zip(grp["actions"][()], following):
        env.step(action)
        error = max(error, float(np.abs(env.sim.get_state().flatten() - expected).max()))
    return error
