"""Learning-curve points during training, shared by the methods whose loop has no curve of its own
(BC, HAC offline and online): ``evaluate_fn(network, progress) -> dict`` (``dthrl train``'s hook)
every ``every`` units of progress, each point kept in memory and appended to ``OUT/history.jsonl``
as it comes, so a long run's curve survives a crash."""

from __future__ import annotations

import json
import os
import time
from typing import Optional

from torch import nn


class LearningCurve:
    """Points every ``every`` units of progress (gradient steps, updates, macro steps) and at the
    end (``final``); ``seconds``: the time spent evaluating, which training times leave out."""

    def __init__(self, evaluate_fn, every: int, out: Optional[str] = None, history: Optional[list[dict]] = None,
                 progress: int = 0):
        self.evaluate_fn, self.every = evaluate_fn, every
        self.path = os.path.join(out, "history.jsonl") if out else None
        self.history: list[dict] = list(history or [])
        """A resumed run's points so far (the file is rewritten to them: later ones are redone)."""
        if self.path and os.path.exists(self.path):
            os.remove(self.path)
        if self.path and self.history:
            with open(self.path, "w") as f:
                f.writelines(json.dumps(point) + "\n" for point in self.history)
        self.next = every
        while every > 0 and self.next <= progress:
            self.next += every
        self.seconds = 0.0

    def maybe(self, network: nn.Module, progress: int, final: bool = False, **extra) -> bool:
        """Take a point if one is due (``extra``, e.g. the loss, recorded with it), ``network`` in
        eval mode while it is evaluated; whether it took one."""
        if self.evaluate_fn is None or self.every <= 0 or (progress < self.next and not final):
            return False
        if self.history and self.history[-1]["step"] == progress:
            return False
        start, training = time.perf_counter(), network.training
        network.eval()
        try:
            self.history.append({"step": progress, **extra, **self.evaluate_fn(network, progress)})
        finally:
            network.train(training)
        self.seconds += time.perf_counter() - start
        if self.path:
            with open(self.path, "a") as f:
                f.write(json.dumps(self.history[-1]) + "\n")
        while self.next <= progress:
            self.next += self.every
        return True
