"""sRGB transfer function (IEC 61966-2-1): decode table for 8-bit codes, exact encode of averages."""
from __future__ import annotations

import numpy as np


def decode(v: np.ndarray) -> np.ndarray:
    """sRGB values in [0, 1] to linear light."""
    v = np.asarray(v, dtype=np.float64)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def encode(lin: np.ndarray) -> np.ndarray:
    """Linear light in [0, 1] to sRGB values in [0, 1]."""
    lin = np.clip(np.asarray(lin, dtype=np.float64), 0.0, 1.0)
    return np.where(lin <= 0.0031308, lin * 12.92, 1.055 * lin ** (1 / 2.4) - 0.055)


DECODE_LUT = decode(np.arange(256) / 255.0).astype(np.float32)  # code -> linear light in [0, 1]


def encode8(lin: np.ndarray) -> np.ndarray:
    """Linear light to the nearest 8-bit sRGB code."""
    return np.rint(encode(lin) * 255.0).astype(np.uint8)
