"""argparse types shared by the subcommands: argparse names the option in their error messages."""
from __future__ import annotations

import argparse
import math


def number(kind, positive: bool = False):
    """A finite number of `kind` (int or float): > 0 when positive, else >= 0."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, not {text!r}") from None
        if not (value > 0 if positive else value >= 0) or not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be {'positive' if positive else 'non-negative'}, not {text!r}")
        return value

    parse.__name__ = f"{'positive' if positive else 'non-negative'} {kind.__name__}"
    return parse


def positive(kind):
    return number(kind, positive=True)


def probability(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a probability, not {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], not {text!r}")
    return value


def byte(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 0..255, not {text!r}") from None
    if not 0 <= v <= 255:
        raise argparse.ArgumentTypeError(f"expected 0..255, not {text!r}")
    return v


def layout_file(text: str) -> str:
    """A layout argument: a file, or the name of a shipped layout (latpanel layout list)."""
    from ..layout.shipped import resolve

    return resolve(text)
