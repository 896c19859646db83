"""The shipped weights, as package data (found with :func:`shipped`, also after a non-editable install).

- ``mtgc_dt_goal_pel.pt``: the MTGC-DT ``goal_pel`` checkpoint (``dthrl eval``'s default), chosen for
  primitives that fail sometimes (docs/RESULTS.md, the shipped default): lengths in cube edges,
  trained on the base and the 30 %-failures data together with the ``intended`` failure rule.
- ``mtgc_dt_objects.pt``: the object-centric model trained on 3- and 4-cube scenes (``dthrl eval
  --checkpoint objects``): scenes of 3 to 6 cubes; the row and seed the generalization section
  chose on tuning episodes (docs/RESULTS.md names them; exported with ``dthrl export checkpoint``).
- ``approach.pt``: the PPO approach policy, weights only (``--approach learned``).
- ``approach_ppo.zip``: the Stable-Baselines3 save it was exported from, kept only to resume
  training (SB3 unpickles it: load such files only from a trusted source).
"""

import os
import pickle
import re
from importlib.resources import files
from typing import Any, BinaryIO, Optional, Union


def shipped(name: str) -> str:
    """The path of the shipped file ``name`` of this folder."""
    return str(files(__name__).joinpath(name))


SHIPPED_POLICIES = {
    "default": ("mtgc_dt_goal_pel.pt", "the fixed-size MTGC-DT goal_pel, 3-cube scenes, chosen for failing primitives"),
    "objects": ("mtgc_dt_objects.pt",
                "the object-centric model trained on 3 and 4 cubes (the generalization section's choice), scenes of 3 to 6 cubes"),
}
"""The shipped high-level policies by name (``dthrl eval --checkpoint NAME``): file, what it is."""


def policy_checkpoint(name_or_path: str) -> str:
    """The checkpoint file ``name_or_path`` means: a shipped policy's (a ``SHIPPED_POLICIES`` name),
    else the path itself. ValueError (one line) for a name whose file this install lacks."""
    if name_or_path not in SHIPPED_POLICIES:
        return name_or_path
    path = shipped(SHIPPED_POLICIES[name_or_path][0])
    if not os.path.isfile(path):
        raise ValueError(f"the shipped checkpoint {name_or_path!r} ({SHIPPED_POLICIES[name_or_path][0]}) is not in this "
                         "install of policies")
    return path


class NotWeightsOnlyError(ValueError):
    """A file whose pickle asks for something other than tensors and plain data (and so could run
    code); raised before anything in it has run. ``global_name``: what it asked for, if torch said."""

    def __init__(self, path: str, global_name: Optional[str]):
        super().__init__(f"{path}: not a weights-only file" + (f" (it asks for {global_name})" if global_name else ""))
        self.path, self.global_name = path, global_name


def load_weights_only(source: Union[str, BinaryIO], device: str = "cpu", name: Optional[str] = None) -> Any:
    """``torch.load(source, weights_only=True)`` (a path or a binary file; ``name`` for messages):
    the one load of every file we read weights from (checkpoints, approach policies, the policy
    inside an SB3 zip). A file whose pickle would build anything else raises
    :class:`NotWeightsOnlyError`; other failures (not a torch file at all) propagate."""
    import torch

    try:
        return torch.load(source, map_location=device, weights_only=True)
    except pickle.UnpicklingError as exc:
        found = re.search(r"Unsupported global: GLOBAL ([\w.]+)", str(exc))
        raise NotWeightsOnlyError(name or str(source), found.group(1) if found else None) from None
