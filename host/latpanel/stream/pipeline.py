"""Source frames -> the cells sent: pictures through latpanel.resample's Resampler (one per
picture size, made when the size first appears, its operator read from the user's operator cache
when an earlier run built it), cell-space frames as they are."""
from __future__ import annotations

import numpy as np

from ..errors import RuntimeFailure


def resampler_class():
    try:
        from ..resample import Resampler
    except ImportError as exc:
        raise RuntimeFailure(f"resampling (latpanel.resample) is not available: {exc}") from None
    return Resampler


class ToCells:
    def __init__(self, layout, fit: str = "contain", resampler=None) -> None:
        self.layout = layout
        self.fit = fit
        self.cells = layout.cells_total
        self._factory = resampler
        self._by_size: dict = {}
        self._last = (None, None)  # a still source hands the same array every frame: resample it once

    def __call__(self, frame: np.ndarray, kind: str) -> np.ndarray:
        if kind == "cells":
            return frame
        if frame is self._last[0]:
            return self._last[1]
        h, w = frame.shape[:2]
        r = self._by_size.get((w, h))
        if r is None:
            if self._factory:
                r = self._factory(self.layout, w, h, fit=self.fit)
            else:
                from ..resample.cache import default_cache

                r = resampler_class()(self.layout, w, h, fit=self.fit, cache=default_cache())
            self._by_size[(w, h)] = r
        out = np.ascontiguousarray(r(frame), dtype=np.uint8)
        if out.shape != (self.cells, 3):
            raise RuntimeFailure(f"the resampler gave {out.shape}, not ({self.cells}, 3)")
        if not frame.flags.writeable:  # only frames that cannot change under us are remembered
            self._last = (frame, out)
        return out
