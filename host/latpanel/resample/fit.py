"""Where the picture goes on the panel: fit (contain, cover, stretch), rotation and mirror.

Panel coordinates are mm, origin bottom-left, y up. Source coordinates are pixels of the image as
stored, u right and v down, pixel (i, j) covering [i, i+1) x [j, j+1). The picture shown is the source
rotated clockwise by `rotate` degrees (as cv2.rotate / np.rot90(k=-rotate/90) turn it), then mirrored:
"h" swaps left and right, "v" top and bottom. That oriented picture is fitted to the panel: "contain"
scales it to fit inside (uniformly, centred; the rest of the panel is black), "cover" scales it to fill
the panel (uniformly, centred; the picture is cropped), "stretch" scales each axis to the panel.
"""
from __future__ import annotations

import numpy as np

FITS = ("contain", "cover", "stretch")
ROTATIONS = (0, 90, 180, 270)
MIRRORS = (None, "h", "v")


def panel_to_source(panel_mm: tuple[float, float], src_w: int, src_h: int, fit: str = "contain",
                    rotate: int = 0, mirror: str | None = None) -> np.ndarray:
    """3 x 3 affine matrix taking homogeneous panel mm (x, y, 1) to source pixels (u, v, 1)."""
    if fit not in FITS:
        raise ValueError(f"fit {fit!r} is not one of {', '.join(FITS)}")
    if rotate not in ROTATIONS:
        raise ValueError(f"rotate {rotate!r} is not one of 0, 90, 180, 270")
    if mirror not in MIRRORS:
        raise ValueError(f"mirror {mirror!r} is not one of None, 'h', 'v'")
    if src_w < 1 or src_h < 1:
        raise ValueError(f"source size {src_w} x {src_h} must be positive")
    pw, ph = panel_mm
    ow, oh = (src_w, src_h) if rotate in (0, 180) else (src_h, src_w)  # the oriented picture
    if fit == "stretch":
        sx, sy = pw / ow, ph / oh
    else:
        s = (min if fit == "contain" else max)(pw / ow, ph / oh)
        sx = sy = s
    left, bottom = (pw - ow * sx) / 2, (ph - oh * sy) / 2
    # panel -> oriented picture (a right, b down)
    m = np.array([[1 / sx, 0, -left / sx], [0, -1 / sy, oh + bottom / sy], [0, 0, 1]])
    # undo the mirror
    if mirror == "h":
        m = np.array([[-1, 0, ow], [0, 1, 0], [0, 0, 1]]) @ m
    elif mirror == "v":
        m = np.array([[1, 0, 0], [0, -1, oh], [0, 0, 1]]) @ m
    # undo the clockwise rotation: oriented (a, b) -> source (u, v)
    w, h = src_w, src_h
    undo = {0: [[1, 0, 0], [0, 1, 0]], 90: [[0, 1, 0], [-1, 0, h]],
            180: [[-1, 0, w], [0, -1, h]], 270: [[0, -1, w], [1, 0, 0]]}[rotate]
    return np.array(undo + [[0, 0, 1]], dtype=float) @ m


def apply(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    pts = np.asarray(pts, dtype=float)
    return pts @ m[:2, :2].T + m[:2, 2]
