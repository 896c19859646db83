"""Argument types shared by every command line (``dthrl`` and the modules' own ``main``)."""

from __future__ import annotations

import argparse


def fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {value}")
    return value


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def size_list(text: str) -> tuple[int, ...]:
    """``"3-6"`` -> (3, 4, 5, 6); ``"3,5"`` -> (3, 5); ``"4"`` -> (4,). ValueError for anything else."""
    try:
        if "-" in text:
            lo, hi = (int(x) for x in text.split("-"))
            sizes = tuple(range(lo, hi + 1))
        else:
            sizes = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise ValueError(f"expected N, A-B or A,B,...; got {text!r}") from None
    if not sizes:
        raise ValueError(f"no sizes in {text!r}")
    return sizes
