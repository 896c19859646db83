"""ManiSkill's own tools on our ManiSkill demo files, unmodified and as a user runs them: replay a
state demo to RGB observations (``replay_trajectory -o rgb --save-traj``), then convert that to a
LeRobot v3.0 dataset (``convert_to_lerobot``), and read the dataset back with pandas/pyarrow."""

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest

from demos.collect import CollectionSpec, collect
from maniskill_dthrl.recording import RENDER_ONLY_KWARGS, replay_env_kwargs

LEROBOT_DEPS = "ManiSkill's convert_to_lerobot needs pandas, pyarrow and opencv (pip install 'pandas<3' 'pyarrow<20')"
TOOL_TIMEOUT_S = 900
IMAGE_SIZE = (64, 48)  # the converter's --image-size (width, height): small, so videos encode fast


def test_recorded_env_kwargs_leave_rendering_to_the_replay():
    made = dict(obs_mode="state", control_mode="pd_ee_pose", render_backend="none", render_mode=None, reward_mode="sparse")
    assert replay_env_kwargs(made) == dict(obs_mode="state", control_mode="pd_ee_pose", reward_mode="sparse")
    assert made["render_backend"] == "none"  # the caller's dict is left alone


def _tool(module: str, *args: str) -> None:
    run = subprocess.run([sys.executable, "-m", f"mani_skill.trajectory.{module}", *args],
                         capture_output=True, text=True, timeout=TOOL_TIMEOUT_S)
    assert run.returncode == 0, f"{module} failed:\n{(run.stderr or run.stdout)[-3000:]}"


# stack by actions (the physics replays to the recorded success), sort by env states.
@pytest.mark.sim
@pytest.mark.slow
# by actions: test_demos' verify; a 5-cube sorting scene that starts in towers replays as well
@pytest.mark.parametrize("task, episodes, use_env_states, num_cubes", [("stack", 1, True, 3), ("sort", 1, True, 5)])
def test_replay_to_rgb_then_convert_to_lerobot(tmp_path, task, episodes, use_env_states, num_cubes):
    pd = pytest.importorskip("pandas", reason=LEROBOT_DEPS)
    pq = pytest.importorskip("pyarrow.parquet", reason=LEROBOT_DEPS)
    cv2 = pytest.importorskip("cv2", reason=LEROBOT_DEPS)

    src = tmp_path / f"{task}.h5"
    collect(CollectionSpec(task, episodes=episodes, expert_fraction=1.0, suboptimal_fraction=0.0, seed=0,
                           num_cubes=num_cubes, initial_towers=num_cubes > 3), out=str(src), progress=False)
    with open(src.with_suffix(".json")) as f:
        recorded_kwargs = json.load(f)["env_info"]["env_kwargs"]
    assert not set(RENDER_ONLY_KWARGS) & set(recorded_kwargs), recorded_kwargs
    with h5py.File(src, "r") as f:
        actions = [f[f"traj_{i}/actions"][:] for i in range(episodes)]
        assert all(bool(f[f"traj_{i}/success"][-1]) for i in range(episodes))
    steps = [len(a) for a in actions]

    # 1. state demo -> RGB demo. Without --allow-failure the tool keeps only the episodes whose
    # replay ends in success: all of them must be there.
    _tool("replay_trajectory", "--traj-path", str(src), "-b", "physx_cpu", "-o", "rgb", "--save-traj",
          *(["--use-env-states"] if use_env_states else []))
    rgb = tmp_path / f"{task}.rgb.pd_joint_pos.physx_cpu.h5"
    with h5py.File(rgb, "r") as f:
        assert sorted(f.keys()) == sorted(f"traj_{i}" for i in range(episodes))
        cameras = sorted(f["traj_0/obs/sensor_data"].keys())
        assert "base_camera" in cameras
        for i in range(episodes):
            traj = f[f"traj_{i}"]
            assert np.array_equal(traj["actions"][:], actions[i]) and bool(traj["success"][-1])
            for cam in cameras:
                frames = traj[f"obs/sensor_data/{cam}/rgb"]
                assert frames.dtype == np.uint8 and frames.shape[0] == steps[i] + 1 and frames.shape[-1] == 3
            assert np.ptp(traj["obs/sensor_data/base_camera/rgb"][0]) > 0  # a rendered picture, not a blank

    # 2. RGB demo -> LeRobot v3.0.
    out = tmp_path / "lerobot"
    width, height = IMAGE_SIZE
    _tool("convert_to_lerobot", "--traj-path", str(rgb), "--output-dir", str(out), "--fps", "20",
          "--image-size", f"{width}x{height}", "--robot-type", "panda")

    # 3. read it back: frames = recorded control steps, actions = recorded actions, one video per camera and episode.
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["robot_type"] == "panda" and info["fps"] == 20
    assert info["total_episodes"] == episodes and info["total_frames"] == sum(steps)
    video_keys = sorted(k for k, v in info["features"].items() if v.get("dtype") == "video")
    assert video_keys == [f"observation.images.{cam}" for cam in cameras]
    assert info["total_videos"] == episodes * len(cameras)
    assert info["features"]["action"]["shape"] == [actions[0].shape[1]]

    data = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet").to_pandas()
    assert len(data) == sum(steps) and np.array_equal(data["index"], np.arange(sum(steps)))
    meta = pd.read_parquet(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    assert meta["length"].tolist() == steps
    for i in range(episodes):
        rows = data[data["episode_index"] == i]
        assert len(rows) == steps[i] and np.array_equal(rows["frame_index"], np.arange(steps[i]))
        assert np.array_equal(np.stack(rows["action"].to_numpy()).astype(np.float32), actions[i])
        for key in video_keys:
            path = out / info["video_path"].format(video_key=key, chunk_index=0, file_index=i)
            video = cv2.VideoCapture(str(path))
            try:
                assert video.isOpened(), path
                assert int(video.get(cv2.CAP_PROP_FRAME_COUNT)) == steps[i]
                ok, frame = video.read()
                assert ok and frame.shape == (height, width, 3)
            finally:
                video.release()


@pytest.mark.sim
def test_old_path_files_still_replay_and_convert(tmp_path):
    """A file recorded on the old control path (``pd_ee_pose`` actions) records that mode, replays
    by actions and by env states with ManiSkill's replay tool, and converts to a training dataset."""
    from demos.convert import to_dataset
    from demos.verify import verify_maniskill

    src = tmp_path / "old.h5"
    collect(CollectionSpec("sort", episodes=1, expert_fraction=1.0, suboptimal_fraction=0.0, seed=3, control="ee_pose"),
            out=str(src), progress=False)
    with open(src.with_suffix(".json")) as f:
        doc = json.load(f)
    assert doc["env_info"]["env_kwargs"]["control_mode"] == doc["episodes"][0]["control_mode"] == "pd_ee_pose"
    with h5py.File(src, "r") as f:
        assert f["traj_0/actions"].shape[1] == 7 and bool(f["traj_0/success"][-1])
    for use_env_states in (False, True):
        report = verify_maniskill(str(src), use_env_states=use_env_states)
        assert report.success_flags_equal == 1.0 and report.max_position_error_m < 1e-3, report
    assert to_dataset([str(src)], str(tmp_path / "old_dataset.h5")).episodes == 1
