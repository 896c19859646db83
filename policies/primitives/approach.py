"""The learned approach primitive: a PPO policy (Stable-Baselines3) that brings the TCP to a point.

The scripted pick primitive approaches its cube along three waypoints (lift to travel height,
travel above the cube, descend to the pre-grasp point 4 cm above it) with straight Cartesian
segments. With ``approach="learned"`` a controller drives the TCP to each of these waypoints with
this policy instead; the grasp itself (the last 4 cm, closing the fingers, lifting) stays
scripted. The waypoints keep the hand above every tower, since the policy sees nothing but its
own TCP and its target.

Everything the policy sees and does is defined here once, for the training env
(:mod:`policies.primitives.approach_env`) and for the controllers of both simulators:

- observation (6,): TCP position and target position, table frame, divided by ``OBS_SCALE``;
- action (4,) in [-1, 1]: TCP position increment (x, y, z) times ``MAX_STEP`` per control step,
  and the gripper (>= 0 open, < 0 closed);
- reward: progress towards the target (+1 per ``MAX_STEP`` of distance gained), a small cost per
  step and per step with the gripper closed, and ``SUCCESS_BONUS`` on reaching it (within
  ``REACH_TOL`` with the gripper open), which ends the episode.

**Policy files are data.** Inference reads a weights-only torch file (``approach.pt``, the format
below) with ``torch.load(weights_only=True)`` and runs the actor in plain torch: no
Stable-Baselines3, nothing unpickled that could run code. A Stable-Baselines3 ``.zip`` (what
training writes, for resuming it) is refused here; :func:`export_approach` turns one into a
``.pt`` without unpickling it.

The weights-only format (``APPROACH_FORMAT``, version ``APPROACH_FORMAT_VERSION``), a dict of
plain data and tensors:

- ``format``: "dthrl-approach"; ``format_version``: 1;
- ``obs_dim``: 6, ``act_dim``: 4; ``obs_scale``: ``OBS_SCALE`` (checked: the observation is
  defined here, and training uses no further normalisation);
- ``net_arch``: hidden widths, e.g. [64, 64]; ``activation``: "tanh" or "relu";
- ``action_low``, ``action_high``: (act_dim,) floats, the bounds the action is clipped to (as
  Stable-Baselines3's ``predict`` does);
- ``state_dict``: the actor as ``torch.nn.Sequential(Linear, act, ..., Linear)`` ("0.weight",
  "0.bias", "2.weight", ...): SB3's ``mlp_extractor.policy_net`` followed by its ``action_net``;
  the deterministic action is its output, clipped;
- ``source``: where it came from (e.g. {"sb3_version": "2.9.2", "num_timesteps": 200704}).
"""

from __future__ import annotations

import io
import json
import os
import re
import zipfile
from typing import Any, Optional

import numpy as np

from policies.checkpoints import NotWeightsOnlyError, load_weights_only, shipped

OBS_SCALE = 0.25
"""Metres per unit of the observation: the workspace maps to about [-1, 1]."""
MAX_STEP = 0.025
"""TCP increment (m) per control step at |action| = 1: the scripted free-move speed."""
REACH_TOL = 0.004
"""Distance (m) to the target that counts as reached: the scripted waypoint tolerance."""
MAX_REACH_STEPS = 60
"""Control steps one reach may take (the longest workspace diagonal needs ~30)."""
STEP_COST = 0.05
CLOSED_GRIPPER_COST = 0.1
SUCCESS_BONUS = 5.0

OBS_DIM = 6
ACT_DIM = 4

TARGET_BOX = ((-0.26, 0.13), (-0.24, 0.24), (0.06, 0.26))
"""Where targets are drawn for training and evaluation (m, table frame): every waypoint of the
pick primitive lies in it (cubes on the table, in bins and on towers; travel heights)."""

SHIPPED_APPROACH = shipped("approach.pt")
"""The approach policy shipped with the repository, weights only (``--approach learned``)."""
SHIPPED_APPROACH_ZIP = shipped("approach_ppo.zip")
"""The Stable-Baselines3 save that ``SHIPPED_APPROACH`` was exported from: only for continuing
its training (``dthrl train-primitive --resume``), never loaded for inference."""

APPROACH_MODES = ("scripted", "learned")

APPROACH_FORMAT = "dthrl-approach"
APPROACH_FORMAT_VERSION = 1
ACTIVATIONS = ("tanh", "relu")


def approach_observation(tcp: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(6,) float32 observation from the (3,) TCP and target positions (m, table frame)."""
    return (np.concatenate([tcp, target]) / OBS_SCALE).astype(np.float32)


def approach_command(tcp: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, bool]:
    """The TCP position to command (m) and whether the gripper is open, for a (4,) action."""
    action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return np.asarray(tcp, dtype=np.float64) + action[:3] * MAX_STEP, bool(action[3] >= 0.0)


def is_reached(tcp: np.ndarray, target: np.ndarray, gripper_open: bool) -> bool:
    """Whether the TCP is within ``REACH_TOL`` of ``target`` with the gripper open."""
    return gripper_open and float(np.linalg.norm(np.asarray(tcp) - target)) <= REACH_TOL


def approach_reward(previous_distance: float, distance: float, gripper_open: bool, reached: bool) -> float:
    """Shaped reward of one control step; distances in metres."""
    reward = (previous_distance - distance) / MAX_STEP - STEP_COST
    if not gripper_open:
        reward -= CLOSED_GRIPPER_COST
    if reached:
        reward += SUCCESS_BONUS
    return float(reward)


def sample_target(rng: np.random.Generator) -> np.ndarray:
    """(3,) target drawn uniformly from ``TARGET_BOX`` (m)."""
    return np.array([rng.uniform(lo, hi) for lo, hi in TARGET_BOX])


# ---- the weights-only policy file ----------------------------------------------------------------
def _one_line(text: str, limit: int = 200) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _is_sb3_zip(path: str) -> bool:
    """Whether ``path`` is a Stable-Baselines3 save (a zip with ``data`` and ``policy.pth``);
    reads the zip's table of contents only."""
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
    except (zipfile.BadZipFile, OSError):
        return False
    return {"data", "policy.pth"} <= names


def _actor(obs_dim: int, act_dim: int, net_arch: list[int], activation: str):
    """The actor MLP: ``Sequential(Linear, act, ..., Linear)``, float32."""
    from torch import nn

    act = {"tanh": nn.Tanh, "relu": nn.ReLU}[activation]
    layers, width = [], obs_dim
    for hidden in net_arch:
        layers += [nn.Linear(width, hidden), act()]
        width = hidden
    layers.append(nn.Linear(width, act_dim))
    return nn.Sequential(*layers)


def read_approach_file(path: str) -> dict[str, Any]:
    """The checked contents of the weights-only approach policy at ``path`` (see the module doc).

    Loads with ``torch.load(weights_only=True)``: tensors and plain data only; a file that would
    unpickle anything else (and could run code) is refused before any of it runs.

    Raises:
        FileNotFoundError: no file at ``path``.
        ValueError (one line): a Stable-Baselines3 ``.zip``, a file that is not weights-only, or
            not an approach policy of this format.
    """
    import torch

    if not os.path.isfile(path):
        raise FileNotFoundError(f"no approach policy at {path!r}; train one with `dthrl train-primitive`")
    if _is_sb3_zip(path) or path.lower().endswith(".zip"):
        raise ValueError(
            f"{path!r} is a .zip: approach policies load from weights-only .pt files only (a Stable-Baselines3 zip "
            f"loads by unpickling, which can run code); convert it with `dthrl export approach ZIP --out POLICY.pt`"
        )
    try:
        data = load_weights_only(path)
    except NotWeightsOnlyError as exc:
        what = f" ({exc.global_name})" if exc.global_name else ""
        raise ValueError(
            f"{path!r} refused: it is not weights-only, loading it would unpickle objects{what} that can run code"
        ) from None
    except Exception as exc:  # not a torch file at all, truncated, ...
        raise ValueError(f"{path!r} is not a weights-only approach policy: {type(exc).__name__}: {_one_line(exc)}") from None

    def bad(why: str) -> ValueError:
        return ValueError(f"{path!r} is not a {APPROACH_FORMAT} policy file: {why}")

    if not isinstance(data, dict) or data.get("format") != APPROACH_FORMAT:
        raise bad(f"no format {APPROACH_FORMAT!r}")
    if data.get("format_version") != APPROACH_FORMAT_VERSION:
        raise bad(f"format_version {data.get('format_version')!r}; this version reads {APPROACH_FORMAT_VERSION}")
    if data.get("obs_dim") != OBS_DIM or data.get("act_dim") != ACT_DIM:
        raise bad(f"observation ({data.get('obs_dim')},), action ({data.get('act_dim')},); want ({OBS_DIM},), ({ACT_DIM},)")
    if not isinstance(data.get("obs_scale"), float) or abs(data["obs_scale"] - OBS_SCALE) > 1e-12:
        raise bad(f"obs_scale {data.get('obs_scale')!r}; this version observes positions / {OBS_SCALE}")
    net_arch = data.get("net_arch")
    if not isinstance(net_arch, list) or not all(isinstance(h, int) and h > 0 for h in net_arch):
        raise bad(f"net_arch {net_arch!r}")
    if data.get("activation") not in ACTIVATIONS:
        raise bad(f"activation {data.get('activation')!r}; want one of {ACTIVATIONS}")
    for key in ("action_low", "action_high"):
        bound = data.get(key)
        if not isinstance(bound, list) or len(bound) != ACT_DIM or not all(isinstance(b, float) for b in bound):
            raise bad(f"{key} {bound!r}")
    state = data.get("state_dict")
    if not isinstance(state, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()):
        raise bad("state_dict is not a dict of tensors")
    try:
        _actor(OBS_DIM, ACT_DIM, net_arch, data["activation"]).load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise bad(f"weights do not fit net_arch {net_arch}: {_one_line(exc)}") from None
    return data


class ApproachPolicy:
    """A trained approach policy: (TCP, target) -> action, deterministic, in plain torch.

    Args:
        path: a weights-only ``.pt`` (:func:`export_approach`; ``dthrl train-primitive`` writes
            one next to its ``.zip``). Read with :func:`read_approach_file`: a ``.zip`` or a file
            that would unpickle code is refused with a ``ValueError``.
    """

    def __init__(self, path: str = SHIPPED_APPROACH):
        import torch

        data = read_approach_file(path)
        self.path = path
        self.net_arch: list[int] = data["net_arch"]
        self.activation: str = data["activation"]
        self.source: dict = data.get("source", {})
        self.actor = _actor(OBS_DIM, ACT_DIM, self.net_arch, self.activation)
        self.actor.load_state_dict(data["state_dict"])
        self.actor.eval()
        self._low = np.asarray(data["action_low"], dtype=np.float32)
        self._high = np.asarray(data["action_high"], dtype=np.float32)
        self._torch = torch

    def predict(self, obs: np.ndarray) -> np.ndarray:
        """(n, 4) float32 deterministic actions for (n, 6) observations (:func:`approach_observation`):
        the actor's mean, clipped to the action bounds (what SB3's ``predict(deterministic=True)`` gives)."""
        torch = self._torch
        with torch.no_grad():
            mean = self.actor(torch.as_tensor(np.asarray(obs, dtype=np.float32).reshape(-1, OBS_DIM))).numpy()
        return np.clip(mean, self._low, self._high)

    def act(self, tcp: np.ndarray, target: np.ndarray) -> np.ndarray:
        """(4,) action for the TCP at ``tcp`` heading to ``target`` (m, table frame)."""
        return np.asarray(self.predict(approach_observation(tcp, target))[0], dtype=np.float64)


def load_approach(approach: Optional[str]) -> Optional[ApproachPolicy]:
    """``None``/"scripted" -> None (the scripted approach); "learned" -> the shipped policy;
    any other string -> the weights-only policy file at that path (a ``.zip`` is refused)."""
    if approach is None or approach == "scripted":
        return None
    return ApproachPolicy(SHIPPED_APPROACH if approach == "learned" else approach)


# ---- from a Stable-Baselines3 save ---------------------------------------------------------------
_SB3_ACTIVATIONS = {"Tanh": "tanh", "ReLU": "relu"}


def _sb3_space(data: dict, key: str, zip_path: str) -> tuple[tuple[int, ...], np.ndarray, np.ndarray]:
    """Shape, low, high of a Box space of SB3's ``data`` JSON, from its readable fields."""
    space = data.get(key)
    if not isinstance(space, dict) or "gymnasium.spaces.box.Box" not in str(space.get(":type:")):
        raise ValueError(f"{zip_path!r}: {key} is not a gymnasium Box")
    shape = tuple(space.get("_shape") or ())
    low, high = (np.array(str(space.get(b, "")).strip("[]").split(), dtype=np.float64) for b in ("low", "high"))
    if len(shape) != 1 or low.shape != shape or high.shape != shape:
        raise ValueError(f"{zip_path!r}: cannot read the {key} bounds")
    return shape, low, high


def export_approach(zip_path: str, pt_path: str) -> dict[str, Any]:
    """Write the weights-only approach policy of a Stable-Baselines3 PPO save to ``pt_path``.

    ``zip_path``: a PPO ``.zip`` with an ``MlpPolicy`` on the approach env (what ``dthrl
    train-primitive`` writes). The zip is read without unpickling anything: its ``data`` entry as
    JSON (only the plain fields: spaces' shapes and bounds, ``policy_kwargs``, ``use_sde``), its
    ``policy.pth`` with ``torch.load(weights_only=True)``; so exporting an untrusted zip runs none of
    it. Returns the file's contents without the weights (format, net_arch, ...).

    Raises:
        ValueError (one line): not such a save (another policy class, a feature extractor with
            weights, gSDE, other spaces).
    """
    import torch

    if not os.path.isfile(zip_path):
        raise FileNotFoundError(f"no Stable-Baselines3 save at {zip_path!r}")
    if not _is_sb3_zip(zip_path):
        raise ValueError(f"{zip_path!r} is not a Stable-Baselines3 save (a .zip with `data` and `policy.pth`)")
    with zipfile.ZipFile(zip_path) as zf:
        try:
            data = json.loads(zf.read("data"))
        except ValueError as exc:
            raise ValueError(f"{zip_path!r}: its `data` entry is not JSON ({_one_line(exc)})") from None
        version = zf.read("_stable_baselines3_version").decode().strip() if "_stable_baselines3_version" in zf.namelist() else None
        try:
            state = load_weights_only(io.BytesIO(zf.read("policy.pth")), name=f"{zip_path}:policy.pth")
        except Exception as exc:
            raise ValueError(f"{zip_path!r}: its policy.pth is not weights-only ({type(exc).__name__}); refused") from None
    if not isinstance(data, dict):
        raise ValueError(f"{zip_path!r}: its `data` entry is not a JSON object")
    policy_class = data.get("policy_class")
    if not isinstance(policy_class, dict) or policy_class.get("__module__") != "stable_baselines3.common.policies":
        raise ValueError(f"{zip_path!r}: not an SB3 ActorCriticPolicy (MlpPolicy) save")
    if data.get("use_sde") is not False:
        raise ValueError(f"{zip_path!r}: gSDE policies are not supported")
    kwargs = data.get("policy_kwargs") or {}
    if not isinstance(kwargs, dict):
        raise ValueError(f"{zip_path!r}: unreadable policy_kwargs")
    activation = "tanh"  # ActorCriticPolicy's default
    if "activation_fn" in kwargs:
        name = re.search(r"\.(\w+)'>$", str(kwargs["activation_fn"]))
        if name is None or name.group(1) not in _SB3_ACTIVATIONS:
            raise ValueError(f"{zip_path!r}: activation {kwargs['activation_fn']!r} is not supported ({', '.join(_SB3_ACTIVATIONS)})")
        activation = _SB3_ACTIVATIONS[name.group(1)]
    if "features_extractor_class" in kwargs or kwargs.get("squash_output", False) is not False:
        raise ValueError(f"{zip_path!r}: a custom feature extractor or squashed output is not supported")
    obs_shape, _, _ = _sb3_space(data, "observation_space", zip_path)
    act_shape, low, high = _sb3_space(data, "action_space", zip_path)
    if obs_shape != (OBS_DIM,) or act_shape != (ACT_DIM,):
        raise ValueError(f"{zip_path!r} is not an approach policy: observation {obs_shape}, action {act_shape}; want (6,), (4,)")
    if not (np.isfinite(low).all() and np.isfinite(high).all()):
        raise ValueError(f"{zip_path!r}: unbounded action space")

    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"{zip_path!r}: policy.pth is not a state dict")
    known = re.compile(r"^(mlp_extractor\.(policy_net|value_net)\.\d+\.(weight|bias)|action_net\.(weight|bias)|"
                       r"value_net\.(weight|bias)|log_std)$")
    extra = sorted(k for k in state if not known.match(k))
    if extra:
        raise ValueError(f"{zip_path!r}: unsupported policy weights {extra[:3]} (a feature extractor with weights?)")
    hidden = sorted(int(m.group(1)) for k in state if (m := re.match(r"mlp_extractor\.policy_net\.(\d+)\.weight$", k)))
    if hidden != list(range(0, 2 * len(hidden), 2)):
        raise ValueError(f"{zip_path!r}: the policy net is not Linear/activation pairs")
    weights: dict[str, torch.Tensor] = {}
    for i in hidden:
        weights[f"{i}.weight"] = state[f"mlp_extractor.policy_net.{i}.weight"]
        weights[f"{i}.bias"] = state[f"mlp_extractor.policy_net.{i}.bias"]
    n = 2 * len(hidden)
    weights[f"{n}.weight"], weights[f"{n}.bias"] = state["action_net.weight"], state["action_net.bias"]
    weights = {k: v.detach().to(torch.float32).clone().contiguous() for k, v in weights.items()}
    net_arch = [int(weights[f"{i}.weight"].shape[0]) for i in hidden]
    declared = kwargs.get("net_arch")
    if isinstance(declared, dict):
        declared = declared.get("pi")
    if declared is not None and list(declared) != net_arch:
        raise ValueError(f"{zip_path!r}: policy_kwargs net_arch {declared} but weights of {net_arch}")

    payload = {
        "format": APPROACH_FORMAT,
        "format_version": APPROACH_FORMAT_VERSION,
        "obs_dim": OBS_DIM,
        "act_dim": ACT_DIM,
        "obs_scale": float(OBS_SCALE),
        "net_arch": net_arch,
        "activation": activation,
        "action_low": [float(v) for v in low],
        "action_high": [float(v) for v in high],
        "source": {"sb3_version": version, "num_timesteps": data.get("num_timesteps"),
                   "exported_from": os.path.basename(zip_path)},
        "state_dict": weights,
    }
    try:
        _actor(OBS_DIM, ACT_DIM, net_arch, activation).load_state_dict(weights, strict=True)
    except RuntimeError as exc:
        raise ValueError(f"{zip_path!r}: the weights do not form an MLP of {net_arch}: {_one_line(exc)}") from None
    directory = os.path.dirname(os.path.abspath(pt_path))
    os.makedirs(directory, exist_ok=True)
    partial = pt_path + ".partial"
    torch.save(payload, partial)
    os.replace(partial, pt_path)
    read_approach_file(pt_path)  # what was written loads weights-only
    return {k: v for k, v in payload.items() if k != "state_dict"}
