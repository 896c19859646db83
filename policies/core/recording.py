"""The interface of a backend's low-level recorder: every control step of a controller's episode,
in the simulator's own demo format.

A controller made with ``record=True`` exposes one as ``controller.recorder`` (None otherwise);
it records from the controller's reset on, and ``demos`` collects through this interface only,
whatever the backend:

    recorder = env.controller.recorder
    recorder.num_steps                            # control steps since the reset
    arrays, meta = recorder.take(truncated_at_end=False)   # one episode's datasets + metadata
    recorder.file_metadata()                      # the native file's environment description

The layouts are the backends' own: ``maniskill_dthrl.recording`` (ManiSkill's ``.h5`` + ``.json``
trajectory format) and ``robosuite_dthrl.recording`` (robosuite's / robomimic's ``demo.hdf5``);
``demos.native`` assembles the returned pieces into files.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any


class EpisodeRecorder(ABC):
    """Records the control steps of one simulator episode at a time (see the module docstring)."""

    @property
    @abstractmethod
    def num_steps(self) -> int:
        """Control steps recorded since the last reset."""

    @abstractmethod
    def take(self, truncated_at_end: bool = False) -> tuple[dict[str, Any], dict[str, Any]]:
        """The episode recorded since the last reset.

        Args:
            truncated_at_end: the macro-level episode ended on its step limit (formats that
                record truncation mark the last step; the others ignore it).
        Returns:
            (arrays, meta): the episode's datasets (a nested dict of arrays, stored as the
            episode's group of the native file) and its per-episode metadata.
        """

    @abstractmethod
    def file_metadata(self) -> dict[str, Any]:
        """The native file's description of the environment (the same for every episode):
        what ``demos.native.finalize`` takes as ``file_meta``."""
