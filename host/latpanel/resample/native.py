"""The C resampling library (kernel.c, coverage.c, scene_means.c) through ctypes: found or built,
loaded once.

An installed package carries it compiled, as the extension module latpanel.resample._kernel
(setup.py); a checkout builds it from its sources into the user cache on first use (latpanel.cbuild,
with -Werror), so an edited kernel is never stale. There is no numpy fallback: when the library
cannot be built or loaded, RuntimeFailure says why (Resampler.apply_reference and
coverage.coverage stay available as the references).

coverage.c builds the operator (operator.build). Kernel(operator, linear) turns an
operator.AreaOperator into the kernel's form, once: full-coverage runs (first pixel, length, cell)
and partly covered pixels (pixel, cell, area), both sorted by pixel so a frame is read front to
back. Each call then allocates only the (cells, 3) result.
"""
from __future__ import annotations

import ctypes
import threading
from pathlib import Path

import numpy as np

from ..cbuild import shared_library
from ..errors import RuntimeFailure
from ..resources import installed
from . import srgb

HERE = Path(__file__).resolve().parent
SOURCES = (HERE / "kernel.c", HERE / "coverage.c", HERE / "scene_means.c")
ABI_VERSION = 3
MAX_POLYGON_VERTICES = 56  # coverage.c: MAX_VERTS - 8
ENC_BINS = 4096

_lock = threading.Lock()
_lib = None


def build_library() -> Path:
    """The library's file: the installed extension module, or the checkout's build in the cache."""
    if installed():
        import importlib.util

        spec = importlib.util.find_spec("latpanel.resample._kernel")
        if spec is None or not spec.origin:
            raise RuntimeFailure("the resampling kernel latpanel.resample._kernel is missing from the "
                                 "installation: reinstall latpanel")
        return Path(spec.origin)
    return shared_library("resample", list(SOURCES), [HERE], {}, what="the resampling kernel", strict=True)


def library() -> ctypes.CDLL:
    global _lib
    with _lock:
        if _lib is None:
            path = build_library()
            try:
                lib = ctypes.CDLL(str(path))
            except OSError as e:
                raise RuntimeFailure(f"loading the resampling kernel {path} failed: {e}") from e
            if lib.lr_abi_version() != ABI_VERSION:
                raise RuntimeFailure(f"the resampling kernel {path} is not version {ABI_VERSION}: "
                                     "reinstall latpanel")
            p, i64 = ctypes.c_void_p, ctypes.c_int64
            lib.lr_apply_linear.restype = None
            lib.lr_apply_linear.argtypes = [p, p, p, p, p, i64, p, p, p, i64, p, i64, p, p, p, p]
            lib.lr_apply_gamma.restype = None
            lib.lr_apply_gamma.argtypes = [p, p, p, p, i64, p, p, p, i64, p, i64, p, p]
            lib.lr_coverage.restype = i64
            lib.lr_coverage.argtypes = [p, p, i64, i64, ctypes.c_int32, ctypes.c_int32,
                                        p, p, p, i64, p, p, p, p, i64, p]
            lib.lr_scene_cells.restype = None
            lib.lr_scene_cells.argtypes = [ctypes.c_int32, p, p, p, p, i64, p, p, i64, p, p, p]
            lib.lr_scene_points.restype = None
            lib.lr_scene_points.argtypes = [ctypes.c_int32, p, p, p, p, p, i64, p, p]
            _lib = lib
        return _lib


def _encode_tables():
    """(guess, bound): bound[c] is the lowest linear value whose nearest 8-bit sRGB code is c + 1
    (the decode of code c + 1/2); guess[i] is the nearest code of i / ENC_BINS, a lower bound of the
    codes in bin i that the kernel corrects upwards against bound."""
    bound = srgb.decode((np.arange(255) + 0.5) / 255.0)
    x = np.arange(ENC_BINS + 1) / ENC_BINS
    guess = np.searchsorted(bound, x, side="right").astype(np.uint8)
    return np.ascontiguousarray(guess), np.ascontiguousarray(bound, np.float64)


_GUESS, _BOUND = _encode_tables()


def _ptr(a: np.ndarray | None) -> int | None:
    return None if a is None else a.ctypes.data


def scene_means(kind: int, param, lut, centres, regular, offsets, shares, edge_cells, edge_mask,
                foreign, foreign_shares, foreign_cells, total, weight) -> None:
    """Accumulate an analytic scene's share-weighted linear light into total and its shares into
    weight (both (cells,) float64, C-contiguous) over the samples of paper.cell_sampling.CellSamples:
    the regular cells at centre + offsets, the edge cells' offsets where edge_mask is set, and the
    foreign samples one by one. The arrays must be C-contiguous in the types CellSamples.native_means
    gives (float64 positions and shares, int32 cell indices, uint8 mask)."""
    # the kernel reads raw memory: a wrong type, shape or stride here is a bug in the caller
    f64, i32 = np.dtype(np.float64), np.dtype(np.int32)
    for a, t, shape in ((param, f64, None), (centres, f64, (len(centres), 2)), (regular, i32, None),
                        (offsets, f64, (len(offsets), 2)), (shares, f64, (len(offsets),)),
                        (edge_cells, i32, None), (edge_mask, np.dtype(np.uint8), (len(edge_cells), len(offsets))),
                        (foreign, f64, (len(foreign_cells), 2)), (foreign_shares, f64, (len(foreign_cells),)),
                        (foreign_cells, i32, None), (total, f64, (len(centres),)), (weight, f64, (len(centres),))):
        assert a.dtype == t and a.flags.c_contiguous and (shape is None or a.shape == shape), (a.dtype, a.shape)
    assert lut is None or (lut.dtype == f64 and lut.flags.c_contiguous)
    for cells in (regular, edge_cells, foreign_cells):
        assert not len(cells) or (0 <= cells.min() and cells.max() < len(centres))
    lib = library()
    m = len(offsets)
    for cells, mask in ((regular, None), (edge_cells, edge_mask)):
        if len(cells):
            lib.lr_scene_cells(kind, _ptr(param), _ptr(lut), _ptr(centres), _ptr(cells), len(cells),
                               _ptr(offsets), _ptr(shares), m, _ptr(mask), _ptr(total), _ptr(weight))
    if len(foreign_cells):
        lib.lr_scene_points(kind, _ptr(param), _ptr(lut), _ptr(foreign), _ptr(foreign_shares),
                            _ptr(foreign_cells), len(foreign_cells), _ptr(total), _ptr(weight))


def _by_pixel(pix: np.ndarray, *others) -> list[np.ndarray]:
    """pix and the (array, dtype) others, contiguous, in ascending pixel order (operator.build
    already gives that order; then nothing is sorted)."""
    pix = np.asarray(pix)
    if len(pix) > 1 and not (pix[1:] >= pix[:-1]).all():
        order = np.argsort(pix, kind="stable")
        pix, others = pix[order], [(a[order], t) for a, t in others]
    return [np.ascontiguousarray(pix, np.int32)] + [np.ascontiguousarray(a, t) for a, t in others]


class Kernel:
    def __init__(self, operator, linear: bool):
        self._lib = library()
        self.linear = linear
        self.cells = operator.cells
        self._run_pix, self._run_len, self._run_cell = _by_pixel(
            operator.run_pix, (operator.run_len, np.int32), (operator.run_cell, np.int32))
        self._part_pix, self._part_cell, self._part_w = _by_pixel(
            operator.part_pix, (operator.part_cell, np.int32), (operator.part_area, np.float32))
        cell_area_px = operator.cell_area_px
        with np.errstate(divide="ignore"):
            inv = np.where(cell_area_px > 0, 1.0 / np.asarray(cell_area_px, float), 0.0)
        self._inv_area = np.ascontiguousarray(inv, np.float64)
        self._acc = np.zeros(3 * self.cells, np.float64)  # scratch, guarded by _call_lock
        self._lut = np.ascontiguousarray(srgb.DECODE_LUT, np.float32)
        self._call_lock = threading.Lock()
        runs = (_ptr(self._run_pix), _ptr(self._run_len), _ptr(self._run_cell), len(self._run_pix))
        parts = (_ptr(self._part_pix), _ptr(self._part_cell), _ptr(self._part_w), len(self._part_pix))
        tail = (_ptr(self._inv_area), self.cells, _ptr(self._acc))
        if linear:
            self._fn = self._lib.lr_apply_linear
            self._head = (_ptr(self._lut),) + runs + parts + tail + (_ptr(_GUESS), _ptr(_BOUND))
        else:
            self._fn = self._lib.lr_apply_gamma
            self._head = runs + parts + tail

    def __call__(self, image: np.ndarray) -> np.ndarray:
        """(cells, 3) uint8 from a C-contiguous (h, w, 3) uint8 image (checked by the caller)."""
        out = np.empty((self.cells, 3), np.uint8)
        with self._call_lock:
            self._fn(image.ctypes.data, *self._head, out.ctypes.data)
        return out
