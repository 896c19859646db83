"""The shipped weights, as package data (found with :func:`shipped`, also after a non-editable install).

- ``mtgc_dt_goal_pel.pt``: the MTGC-DT ``goal_pel`` checkpoint (``dthrl eval``'s default).
- ``approach.pt``: the PPO approach policy, weights only (``--approach learned``).
- ``approach_ppo.zip``: the Stable-Baselines3 save it was exported from, kept only to resume
  training (SB3 unpickles it: load such files only from a trusted source).
"""

from importlib.resources import files


def shipped(name: str) -> str:
    """The path of the shipped file ``name`` of this folder."""
    return str(files(__name__).joinpath(name))
