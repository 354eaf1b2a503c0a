"""A drawing surface in world units (y up) on an OpenCV image (y down), for PNG pictures."""
from __future__ import annotations

import numpy as np


class Canvas:
    """Maps the world rectangle [x0, x1] x [y0, y1] onto an image of `scale` pixels per unit."""

    SUB = 4  # fixed-point bits for sub-pixel anti-aliased drawing

    def __init__(self, x0: float, y0: float, x1: float, y1: float, scale: float, margin_px: int = 0,
                 background=(255, 255, 255)):
        import cv2  # noqa: F401  (fail early with a clear import error)

        self.x0, self.y1, self.scale, self.margin = x0, y1, scale, margin_px
        self.width = int(round((x1 - x0) * scale)) + 2 * margin_px
        self.height = int(round((y1 - y0) * scale)) + 2 * margin_px
        self.image = np.empty((self.height, self.width, 3), np.uint8)
        self.image[:] = background[::-1]

    def px(self, pts) -> np.ndarray:
        """World points (k, 2) to fixed-point pixel coordinates."""
        pts = np.asarray(pts, dtype=float).reshape(-1, 2)
        u = (pts[:, 0] - self.x0) * self.scale + self.margin
        v = (self.y1 - pts[:, 1]) * self.scale + self.margin
        return np.round(np.stack([u, v], axis=1) * (1 << self.SUB)).astype(np.int32)

    @staticmethod
    def _bgr(rgb):
        return tuple(int(c) for c in rgb[::-1])

    def polygon(self, pts, fill=None, outline=None, width: int = 1) -> None:
        import cv2

        p = self.px(pts)
        if fill is not None:
            cv2.fillPoly(self.image, [p], self._bgr(fill), cv2.LINE_AA, self.SUB)
        if outline is not None:
            cv2.polylines(self.image, [p], True, self._bgr(outline), width, cv2.LINE_AA, self.SUB)

    def line(self, a, b, color, width: int = 1) -> None:
        import cv2

        p = self.px([a, b])
        cv2.line(self.image, tuple(p[0]), tuple(p[1]), self._bgr(color), width, cv2.LINE_AA, self.SUB)

    def arrow(self, a, b, color, width: int = 2) -> None:
        import cv2

        p = self.px([a, b])
        cv2.arrowedLine(self.image, tuple(p[0]), tuple(p[1]), self._bgr(color), width, cv2.LINE_AA,
                        self.SUB, 0.08)

    def circle(self, centre, radius: float, color, width: int = 1, fill: bool = False) -> None:
        import cv2

        p = self.px([centre])[0]
        r = int(round(radius * self.scale * (1 << self.SUB)))
        cv2.circle(self.image, tuple(p), r, self._bgr(color), -1 if fill else width, cv2.LINE_AA, self.SUB)

    def dots(self, pts, radius_px: float, color) -> None:
        import cv2

        r = max(1, int(round(radius_px * (1 << self.SUB))))
        for p in self.px(pts):
            cv2.circle(self.image, tuple(p), r, self._bgr(color), -1, cv2.LINE_AA, self.SUB)

    def text_px(self, text: str, u: int, v: int, size: float = 0.5, color=(0, 0, 0), centred=False) -> None:
        """Text at pixel position (u, v) (baseline left, or centre when centred)."""
        import cv2

        font = cv2.FONT_HERSHEY_SIMPLEX
        thickness = 1 if size < 0.8 else 2
        if centred:
            (w, h), _ = cv2.getTextSize(text, font, size, thickness)
            u, v = u - w // 2, v + h // 2
        cv2.putText(self.image, text, (int(u), int(v)), font, size, self._bgr(color), thickness, cv2.LINE_AA)

    def text(self, text: str, at, size: float = 0.4, color=(0, 0, 0)) -> None:
        """Text centred on a world point."""
        p = self.px([at])[0] >> self.SUB
        self.text_px(text, p[0], p[1], size, color, centred=True)

    def save(self, path) -> None:
        from .outputs import write_picture

        write_picture(path, self.image)
