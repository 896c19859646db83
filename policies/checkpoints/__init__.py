"""The shipped weights, as package data (found with :func:`shipped`, also after a non-editable install).

- ``mtgc_dt_goal_pel.pt``: the MTGC-DT ``goal_pel`` checkpoint (``dthrl eval``'s default).
- ``approach_ppo.zip``: the PPO approach policy (``--approach learned``).
"""

from importlib.resources import files


def shipped(name: str) -> str:
    """The path of the shipped file ``name`` of this folder."""
    return str(files(__name__).joinpath(name))
