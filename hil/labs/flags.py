"""argparse types for the labs' flags: a bad value is refused while parsing, with a message naming the flag
(``--duration must be > 0 s, got '-1'``), before any brick is opened.  Light on purpose: ``hil.labs.cli`` and
every lab's ``add_arguments`` use it without importing numpy."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path

__all__ = ["positive", "non_negative", "in_range", "existing_file"]


def _number(flag: str, kind: type, text: str) -> float:
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{flag} must be a number, got {text!r}") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{flag} must be finite, got {text!r}")
    return value


def positive(flag: str, unit: str = "", kind: type = float) -> Callable[[str], float]:
    """A number > 0 (periods, durations)."""
    def conv(text: str) -> float:
        value = _number(flag, kind, text)
        if value <= 0:
            raise argparse.ArgumentTypeError(f"{flag} must be > 0{' ' + unit if unit else ''}, got {text!r}")
        return value

    return conv


def non_negative(flag: str, unit: str = "", kind: type = float) -> Callable[[str], float]:
    """A number ≥ 0 (a friction torque, a delay)."""
    def conv(text: str) -> float:
        value = _number(flag, kind, text)
        if value < 0:
            raise argparse.ArgumentTypeError(f"{flag} must be ≥ 0{' ' + unit if unit else ''}, got {text!r}")
        return value

    return conv


def in_range(flag: str, low: float, high: float, unit: str = "") -> Callable[[str], float]:
    """A number in the open interval (low, high) (an overshoot in percent)."""
    def conv(text: str) -> float:
        value = _number(flag, float, text)
        if not low < value < high:
            raise argparse.ArgumentTypeError(f"{flag} must be between {low:g} and {high:g}"
                                             f"{' ' + unit if unit else ''} (exclusive), got {text!r}")
        return value

    return conv


def existing_file(flag: str) -> Callable[[str], Path]:
    """A path to a file that exists (read later, so a typo fails now and not after a long run)."""
    def conv(text: str) -> Path:
        path = Path(text)
        if not path.is_file():
            raise argparse.ArgumentTypeError(f"{flag}: no such file {text!r}")
        return path

    return conv
