"""Evaluation of high-level policies: metrics, the episode runner (worker processes, learning
curves) and videos."""
