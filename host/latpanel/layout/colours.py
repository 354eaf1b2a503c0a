"""Colour channels: the canonical numbering and a chain's shift order."""
from __future__ import annotations

# The firmware's frame buffer stores a cell's colours in this order (restricted to those present);
# power.ma_per_channel is indexed the same way.
CANONICAL = "RGBWA"


def canonical_channels(color_order: str) -> str:
    """The colours of a chain in canonical order, e.g. GRB -> RGB."""
    return "".join(c for c in CANONICAL if c in color_order)


def slot_channels(color_order: str) -> list[int]:
    """For each channel slot in shift order, the canonical index of its colour (GRB -> [1, 0, 2])."""
    canon = canonical_channels(color_order)
    return [canon.index(c) for c in color_order]


def default_color_order(channels: int) -> str | None:
    return {1: "W", 3: "RGB", 4: "RGBW", 5: "RGBWA"}.get(channels)
