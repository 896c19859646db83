"""The learned approach primitive (PPO) and perception mode (RGB-D cameras), in both simulators."""

from dataclasses import replace

import numpy as np
import pytest
from conftest import stack_config

from policies.core import geometry as g
from policies.primitives import approach as ap
from policies.primitives.perception import (
    RGBDFrame,
    backproject,
    estimate_cube_position,
    intrinsic_from_fovy,
    look_at,
    perception_camera_poses,
)


# ---- the approach primitive's definitions --------------------------------------------------------
def test_approach_reward_pays_progress_and_the_bonus_and_charges_a_closed_gripper():
    step = ap.MAX_STEP
    assert ap.approach_reward(0.10, 0.10 - step, True, False) == pytest.approx(1.0 - ap.STEP_COST)
    assert ap.approach_reward(0.10, 0.10 + step / 2, True, False) == pytest.approx(-0.5 - ap.STEP_COST)
    closed = ap.approach_reward(0.10, 0.10 - step, False, False)
    assert closed == pytest.approx(1.0 - ap.STEP_COST - ap.CLOSED_GRIPPER_COST)
    assert ap.approach_reward(0.01, 0.002, True, True) == pytest.approx(0.008 / step - ap.STEP_COST + ap.SUCCESS_BONUS)


def test_reached_needs_the_tolerance_and_an_open_gripper():
    target = np.array([0.0, 0.1, 0.2])
    near = target + [ap.REACH_TOL * 0.9, 0, 0]
    assert ap.is_reached(near, target, gripper_open=True)
    assert not ap.is_reached(near, target, gripper_open=False)
    assert not ap.is_reached(target + [0, 0, ap.REACH_TOL * 1.1], target, gripper_open=True)


def test_approach_command_is_a_clipped_increment():
    tcp = np.array([0.1, 0.0, 0.2])
    target, gripper_open = ap.approach_command(tcp, [2.0, -0.5, 0.0, -0.1])
    np.testing.assert_allclose(target, tcp + [ap.MAX_STEP, -0.5 * ap.MAX_STEP, 0.0])
    assert not gripper_open


# ---- the training env, on ManiSkill --------------------------------------------------------------
@pytest.fixture(scope="module")
def approach_env():
    from policies.primitives.approach_env import ApproachEnv

    env = ApproachEnv(backend="maniskill", max_steps=40)
    yield env
    env.close()


def _towards(env, gripper=1.0):
    return np.r_[np.clip((env.target - env.tcp) / ap.MAX_STEP, -1, 1), gripper]


@pytest.mark.sim
def test_env_rewards_progress_and_terminates_on_reaching(approach_env):
    env = approach_env
    obs, info = env.reset(seed=3, options={"new_scene": True})
    np.testing.assert_allclose(obs * ap.OBS_SCALE, np.r_[env.tcp, env.target], atol=1e-6)
    distance, total, terminated, steps = info["distance"], 0.0, False, 0
    while not terminated:
        obs, reward, terminated, truncated, info = env.step(_towards(env))
        progress = (distance - info["distance"]) / ap.MAX_STEP
        bonus = ap.SUCCESS_BONUS if terminated else 0.0
        assert reward == pytest.approx(progress - ap.STEP_COST + bonus, abs=1e-9)
        distance, total, steps = info["distance"], total + reward, steps + 1
        assert not truncated, "a straight drive at the target reaches it within the limit"
    assert info["reached"] and info["distance"] <= ap.REACH_TOL
    assert total > ap.SUCCESS_BONUS


@pytest.mark.sim
def test_env_truncates_at_its_step_limit_and_a_closed_gripper_never_succeeds(approach_env):
    env = approach_env
    env.reset(seed=4)
    outcomes = []
    for _ in range(env.max_steps):
        _, reward, terminated, truncated, info = env.step(_towards(env, gripper=-1.0))
        outcomes.append((terminated, truncated))
    assert not any(t for t, _ in outcomes[:-1]) and outcomes[-1] == (False, True)
    assert info["distance"] <= ap.REACH_TOL, "it got there, but with the gripper closed"
    assert reward < 0


# ---- the shipped policy as the pick primitive's approach -----------------------------------------
class _CountingPolicy:
    """Wraps an ApproachPolicy and counts its decisions."""

    def __init__(self, policy):
        self.policy, self.calls = policy, 0

    def act(self, tcp, target):
        self.calls += 1
        return self.policy.act(tcp, target)


@pytest.mark.sim
@pytest.mark.parametrize("backend", ["maniskill", "robosuite"])
def test_shipped_policy_plugs_into_the_pick_primitive(backend):
    from policies.core.controller import make_controller

    controller = make_controller(backend, "stack", approach="learned")
    try:
        assert controller.approach == "learned" and controller.approach_policy.path == ap.SHIPPED_APPROACH
        counter = controller.approach_policy = _CountingPolicy(controller.approach_policy)
        controller.reset(seed=0, options={"episode_config": stack_config()})
        result = controller.execute("pick(green)")
        assert result.success, result.reason
        assert counter.calls >= 10, "the policy drove the approach"
        assert controller.evaluate()["success"] is False
    finally:
        controller.close()


def test_a_missing_or_wrong_policy_file_is_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="train-primitive"):
        ap.ApproachPolicy(str(tmp_path / "none.pt"))
    assert ap.load_approach("scripted") is None and ap.load_approach(None) is None
    import torch

    wrong = tmp_path / "wrong.pt"
    torch.save({"format": "something-else", "state_dict": {}}, wrong)
    with pytest.raises(ValueError, match="dthrl-approach"):
        ap.ApproachPolicy(str(wrong))
    payload = torch.load(ap.SHIPPED_APPROACH, map_location="cpu", weights_only=True)
    payload["net_arch"] = [32, 32]  # weights of 64 x 64
    torch.save(payload, wrong)
    with pytest.raises(ValueError, match="do not fit net_arch"):
        ap.ApproachPolicy(str(wrong))


# ---- policy files are data: weights only, a file that would run code is refused ------------------
def test_shipped_policy_is_weights_only_and_acts_as_sb3_predict():
    import torch
    from stable_baselines3 import PPO

    payload = torch.load(ap.SHIPPED_APPROACH, map_location="cpu", weights_only=True)
    assert payload["format"] == ap.APPROACH_FORMAT and payload["format_version"] == ap.APPROACH_FORMAT_VERSION
    policy = ap.ApproachPolicy()
    model = PPO.load(ap.SHIPPED_APPROACH_ZIP, device="cpu")  # the shipped, trusted save it was exported from
    rng = np.random.default_rng(0)
    lo, hi = np.array(ap.TARGET_BOX).T
    for _ in range(50):
        tcp, target = rng.uniform(lo - 0.05, hi + 0.05), rng.uniform(lo - 0.05, hi + 0.05)
        expected, _ = model.predict(ap.approach_observation(tcp, target), deterministic=True)
        np.testing.assert_array_equal(policy.act(tcp, target), np.asarray(expected, dtype=np.float64))
    obs = rng.uniform(-4, 4, (500, 6)).astype(np.float32)  # the whole observation box, clipping included
    np.testing.assert_array_equal(policy.predict(obs), model.predict(obs, deterministic=True)[0])


def test_shipped_policy_is_the_export_of_the_shipped_zip(tmp_path):
    import torch

    header = ap.export_approach(ap.SHIPPED_APPROACH_ZIP, str(tmp_path / "approach.pt"))
    assert header["net_arch"] == [64, 64] and header["activation"] == "tanh"
    mine = torch.load(tmp_path / "approach.pt", map_location="cpu", weights_only=True)
    shipped = torch.load(ap.SHIPPED_APPROACH, map_location="cpu", weights_only=True)
    assert {k: v for k, v in mine.items() if k != "state_dict"} == {k: v for k, v in shipped.items() if k != "state_dict"}
    assert mine["state_dict"].keys() == shipped["state_dict"].keys()
    for key, tensor in shipped["state_dict"].items():
        assert torch.equal(mine["state_dict"][key], tensor), key


def test_inference_does_not_import_stable_baselines3():
    import subprocess
    import sys

    code = ("import sys, numpy as np; from policies.primitives.approach import load_approach; "
            "p = load_approach('learned'); p.act(np.zeros(3), np.ones(3) * 0.1); "
            "assert 'stable_baselines3' not in sys.modules, 'SB3 imported'")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


class _Payload:
    """Unpickling this runs code: it creates ``path``."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (exec, (f"open({self.path!r}, 'w').close()",))


def _crafted_files(tmp_path):
    """Files that would run code (create ``marker``) if unpickled: a torch file and a raw pickle
    named .pt, and a Stable-Baselines3-looking zip whose entries are the same pickles."""
    import pickle
    import zipfile

    import torch

    marker = tmp_path / "marker"
    torch_file, raw_pickle, sb3_zip = tmp_path / "crafted.pt", tmp_path / "raw.pt", tmp_path / "crafted.zip"
    torch.save({"format": ap.APPROACH_FORMAT, "state_dict": _Payload(marker)}, torch_file)
    raw_pickle.write_bytes(pickle.dumps(_Payload(marker)))
    with zipfile.ZipFile(sb3_zip, "w") as zf:
        zf.writestr("data", '{"policy_class": {":type:": "x", ":serialized:": "' +
                    __import__("base64").b64encode(pickle.dumps(_Payload(marker))).decode() + '"}}')
        zf.writestr("policy.pth", torch_file.read_bytes())
    return marker, {"torch": torch_file, "pickle": raw_pickle, "zip": sb3_zip}


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
@pytest.mark.parametrize("kind", ["torch", "pickle", "zip"])
def test_a_file_that_would_run_code_is_refused_in_one_line(tmp_path, kind):
    import pickle

    marker, files = _crafted_files(tmp_path)
    pickle.loads(pickle.dumps(_Payload(tmp_path / "check")))  # the payload works when unpickled
    assert (tmp_path / "check").exists()
    path = str(files[kind])
    for load in (ap.load_approach, ap.ApproachPolicy):
        with pytest.raises(ValueError) as caught:
            load(path)
        assert "\n" not in str(caught.value)
        assert ("export approach" if kind == "zip" else "not weights-only") in str(caught.value)
    assert not marker.exists(), "the file's code ran"


def test_the_shipped_zip_is_refused_for_inference_with_the_way_out():
    with pytest.raises(ValueError, match="export approach"):
        ap.load_approach(ap.SHIPPED_APPROACH_ZIP)


def test_export_reads_an_untrusted_zip_without_running_it(tmp_path):
    marker, files = _crafted_files(tmp_path)
    with pytest.raises(ValueError, match="not weights-only"):
        ap.export_approach(str(files["zip"]), str(tmp_path / "out.pt"))
    assert not marker.exists() and not (tmp_path / "out.pt").exists()


@pytest.mark.parametrize("kind", ["torch", "zip"])
def test_cli_refuses_a_file_that_would_run_code_before_any_simulator(tmp_path, capsys, monkeypatch, kind):
    import maniskill_dthrl.controller as ms
    from policies.cli import main

    def no_simulator(*args, **kwargs):
        raise AssertionError("a simulator was started before the policy file was checked")

    monkeypatch.setattr(ms, "gym", type("NoGym", (), {"make": staticmethod(no_simulator)}))
    marker, files = _crafted_files(tmp_path)
    argv = ["expert", "--task", "stack", "--episodes", "1", "--approach", str(files[kind]), "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("dthrl expert: error:")
    assert ("export approach" if kind == "zip" else "not weights-only") in err
    assert not marker.exists(), "the file's code ran"


# ---- perception: the camera model ----------------------------------------------------------------
def _render_plane_points(points, intrinsic, cam_to_table, size):
    """A depth image with each table-frame point written into its pixel (no occlusion)."""
    width, height = size
    table_to_cam = np.linalg.inv(cam_to_table)
    cam = points @ table_to_cam[:3, :3].T + table_to_cam[:3, 3]
    uv = cam @ intrinsic.T
    u, v = uv[:, 0] / uv[:, 2] - 0.5, uv[:, 1] / uv[:, 2] - 0.5
    depth = np.zeros((height, width))
    mask = np.zeros((height, width), bool)
    iu, iv = np.round(u).astype(int), np.round(v).astype(int)
    depth[iv, iu] = cam[:, 2]
    mask[iv, iu] = True
    return depth, mask, (u, v)


def test_backprojection_inverts_the_pinhole_projection_on_a_known_camera():
    pose = look_at([0.0, 0.8, 0.6], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(pose[:3, 2], -pose[:3, 3] / np.linalg.norm(pose[:3, 3]))  # z looks at the target
    assert pose[2, 1] < 0  # image y points down in the world
    K = intrinsic_from_fovy(0.8, 64, 48)
    assert K[0, 0] == pytest.approx(24 / np.tan(0.4)) and K[0, 2] == 32 and K[1, 2] == 24
    # Points exactly at pixel centres: back-projection must return them.
    table_to_cam = np.linalg.inv(pose)
    rng = np.random.default_rng(0)
    u, v = rng.integers(0, 64, 30), rng.integers(0, 48, 30)
    keep = np.unique(v * 64 + u, return_index=True)[1]
    u, v = u[keep], v[keep]
    z = rng.uniform(0.5, 1.2, len(u))
    cam = np.stack([(u + 0.5 - 32) / K[0, 0] * z, (v + 0.5 - 24) / K[1, 1] * z, z], 1)
    truth = cam @ pose[:3, :3].T + pose[:3, 3]
    depth = np.zeros((48, 64))
    depth[v, u] = z
    got = backproject(depth, K, pose)
    order = np.lexsort((u, v))  # backproject returns pixels in row-major order
    np.testing.assert_allclose(got, truth[order], atol=1e-12)
    np.testing.assert_allclose(np.linalg.inv(table_to_cam), pose)


def _synthetic_top_face() -> tuple[RGBDFrame, np.ndarray]:
    """One 512x512 view from the first perception camera of cube 0's top face alone (segmentation
    id 7; cubes 1 and 2 out of view), and that cube's true centre (m, table frame)."""
    pose = perception_camera_poses()[0]
    size = (512, 512)
    K = intrinsic_from_fovy(g.PERCEPTION_CAMERA_FOVY, *size)
    centre = np.array([-0.1, 0.05, g.CUBE_HALF_SIZE])
    s = np.linspace(-g.CUBE_HALF_SIZE, g.CUBE_HALF_SIZE, 200)
    xs, ys = np.meshgrid(s, s)
    top = np.stack([xs.ravel() + centre[0], ys.ravel() + centre[1], np.full(xs.size, 2 * g.CUBE_HALF_SIZE)], 1)
    depth, mask, _ = _render_plane_points(top, K, pose, size)
    return RGBDFrame(depth, np.where(mask, 7, 0), (7, 8, 9), K, pose), centre


def test_cube_centre_from_a_synthetic_top_face():
    frame, centre = _synthetic_top_face()
    np.testing.assert_allclose(estimate_cube_position([frame], 0), centre, atol=1.5e-3)
    assert estimate_cube_position([frame], 1) is None  # not in view


def test_sensor_noise_moves_the_estimate_by_its_size_and_can_swap_the_cubes_labels():
    from dataclasses import replace

    from policies.primitives.perception import SENSOR_NOISE, SensorNoise, corrupt

    frame, centre = _synthetic_top_face()
    pose = frame.cam_to_table
    kept = frame.depth.copy()
    shifted = corrupt(frame, SensorNoise(0.0, 0.0, pose_std=0.01, wrong_segment=0.0), np.random.default_rng(1))
    moved = shifted.cam_to_table[:3, 3] - pose[:3, 3]  # a calibration error moves every point, so the estimate
    assert 0.001 < np.linalg.norm(moved) < 0.1
    np.testing.assert_allclose(estimate_cube_position([shifted], 0) - estimate_cube_position([frame], 0), moved, atol=1e-9)
    low = replace(SENSOR_NOISE["camera_noise_low"], pose_std=0.0)
    frames = [corrupt(frame, low, np.random.default_rng(k)) for k in range(30)]
    # the noise-free rule (points within 1 mm of the highest) misses the face in about half the noisy frames ...
    naive = [e for e in (estimate_cube_position([f], 0) for f in frames) if e is not None]
    assert 5 <= len(naive) < 30
    # ... the rule for a sensor of known depth noise sees it in every one, to about a millimetre
    robust = [estimate_cube_position([f], 0, depth_std=low.depth_std) for f in frames]
    assert all(e is not None for e in robust) and np.mean([np.abs(e - centre).max() for e in robust]) < 0.002
    assert np.array_equal(frame.depth, kept)  # the frame itself is left as it was
    one = corrupt(frame, SENSOR_NOISE["camera_noise_high"], np.random.default_rng(3))
    again = corrupt(frame, SENSOR_NOISE["camera_noise_high"], np.random.default_rng(3))
    assert np.array_equal(one.depth, again.depth) and np.array_equal(one.cam_to_table, again.cam_to_table)  # seeded
    swapped = corrupt(frame, SensorNoise(0.0, 0.0, 0.0, wrong_segment=1.0), np.random.default_rng(0))
    assert estimate_cube_position([swapped], 0) is None  # its pixels now carry another cube's label
    assert any(estimate_cube_position([swapped], c) is not None for c in (1, 2))


def _synthetic_cube(yaw: float) -> tuple[RGBDFrame, np.ndarray]:
    """One 512x512 view from the first perception camera of cube 0 whole (top and side faces, the
    nearest surface in each pixel), yawed by ``yaw`` (rad), and its true centre (m, table frame)."""
    pose = perception_camera_poses()[0]
    size = (512, 512)
    K = intrinsic_from_fovy(g.PERCEPTION_CAMERA_FOVY, *size)
    centre, h = np.array([0.05, -0.03, g.CUBE_HALF_SIZE]), g.CUBE_HALF_SIZE
    a, b = (x.ravel() for x in np.meshgrid(np.linspace(-h, h, 150), np.linspace(-h, h, 150)))
    faces = [np.stack([a, b, np.full_like(a, h)], 1)] + [
        np.stack(f, 1) for sign in (-h, h) for f in ((np.full_like(a, sign), a, b), (a, np.full_like(a, sign), b))]
    c, s = np.cos(yaw), np.sin(yaw)
    points = np.concatenate(faces) @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + centre
    cam = points @ np.linalg.inv(pose)[:3, :3].T + np.linalg.inv(pose)[:3, 3]
    uv = cam @ K.T
    u, v = (np.round(uv[:, i] / uv[:, 2] - 0.5).astype(int) for i in (0, 1))
    depth = np.zeros(size[::-1])
    far_first = np.argsort(-cam[:, 2])  # nearer points overwrite farther ones: the visible faces
    depth[v[far_first], u[far_first]] = cam[far_first, 2]
    return RGBDFrame(depth, np.where(depth > 0, 7, 0), (7, 8, 9), K, pose), centre


def test_a_noisy_sensor_still_finds_a_whole_cubes_top_face_among_its_sides():
    from policies.primitives.perception import SENSOR_NOISE, corrupt

    for level in ("camera_noise_low", "camera_noise_high"):
        noise = replace(SENSOR_NOISE[level], pose_std=0.0, wrong_segment=0.0)  # the depth alone
        errors = []
        for k, yaw in enumerate((0.1, 0.5, 0.9)):
            frame, centre = _synthetic_cube(yaw)
            assert np.abs(estimate_cube_position([frame], 0) - centre).max() < 1.5e-3  # noise-free, sides and all
            noisy = corrupt(frame, noise, np.random.default_rng(k))
            errors.append(np.abs(estimate_cube_position([noisy], 0, depth_std=noise.depth_std) - centre).max())
        assert max(errors) < 3e-3, (level, errors)  # 5 mm depth noise, 10 % dropped pixels: still ~1 mm


# ---- perception in the simulators: known scenes --------------------------------------------------
@pytest.fixture(scope="module", params=["maniskill", "robosuite"])
def camera_controller(request):
    from policies.core.controller import make_controller

    controller = make_controller(request.param, "stack", perception="camera")
    yield controller
    controller.close()


@pytest.mark.sim
def test_cameras_sit_where_the_geometry_says(camera_controller):
    camera_controller.reset(seed=0, options={"episode_config": stack_config()})
    frames = camera_controller.capture_rgbd()
    assert len(frames) == len(g.PERCEPTION_CAMERA_EYES)
    for frame, pose in zip(frames, perception_camera_poses()):
        np.testing.assert_allclose(frame.cam_to_table, pose, atol=1e-5)
        assert frame.depth.shape == tuple(reversed(g.PERCEPTION_CAMERA_SIZE))


@pytest.mark.sim
def test_camera_estimates_on_a_known_scene(camera_controller):
    h = g.CUBE_HALF_SIZE
    xyz = np.array([[-0.12, 0.0, h], [-0.06, 0.16, h], [-0.12, 0.0, 3 * h]])  # blue on red, green alone
    config = stack_config(order=(0, 2, 1), cube_xyz=xyz, yaw=(0.0, 0.4, 0.0))
    camera_controller.reset(seed=0, options={"episode_config": config})
    camera_controller.hold(10)
    truth = camera_controller.abstract_state()
    from policies.core.state import decode_state

    cube_pos = decode_state(truth).cube_pos
    frames = camera_controller.capture_rgbd()
    for cube in (1, 2):  # green alone, blue on top of red (red's top face is covered)
        np.testing.assert_allclose(estimate_cube_position(frames, cube), cube_pos[cube], atol=2.5e-3)
    assert estimate_cube_position(frames, 0) is None


@pytest.mark.sim
def test_a_noisy_sensor_moves_the_simulators_estimates_by_its_size(camera_controller):
    from policies.experiments.primitive_eval import evaluate_perception

    clean, noisy = (evaluate_perception("stack", camera_controller.backend, scenes=3, progress=False,
                                        controller=camera_controller, perception=mode)
                    for mode in ("camera", "camera_noise_high"))
    assert clean.cubes == noisy.cubes > 0 and clean.not_visible == 0
    # 1 cm calibration error per axis, 5 mm depth noise: errors of about 1-2 cm against ~1 mm
    assert clean.mean_error_mm < 3.0 and 5.0 < noisy.mean_error_mm < 60.0


@pytest.mark.sim
def test_expert_plan_succeeds_with_perception_and_the_learned_approach():
    from policies.core.expert import run_expert

    # ManiSkill only: robosuite's side of both options is covered above, and its episodes are slow.
    report, _ = run_expert("sort", "maniskill", episodes=1, seed=7, progress=False, approach="learned", perception="camera")
    assert report.success_rate == 1.0, report.failures


def test_cli_refuses_a_missing_approach_policy(tmp_path, capsys):
    from policies.cli import main

    assert main(["expert", "--episodes", "1", "--approach", str(tmp_path / "nope.zip")]) == 2
    assert "no policy file" in capsys.readouterr().err
