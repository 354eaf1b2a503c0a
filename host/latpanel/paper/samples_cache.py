"""The cells' sample points (cell_sampling.CellSamples) kept on disk, as the resampling operators
are (resample/cache.py), so that a pattern source built before is built again from them instead of
the exact geometry: the geometry is most of a cold build, the C evaluation the rest.

One file per layout and k in the user cache folder (cell_samples/; LATPANEL_CACHE_DIR=DIR puts it in
DIR/cell_samples). The key holds the SHA-256 of the layout's canonical form and of the source files
that make the samples (this package's cell_sampling.py and the layout geometry it calls), so an
edited layout or an edited geometry never reads a stale file. A file that is missing, unreadable,
corrupt or inconsistent with the layout is rebuilt; a cache that cannot be written only warns.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from ..npz_cache import NpzCache
from ..user_cache import cache_root
from .cell_sampling import CellSamples

MAX_BYTES = 128 * 2 ** 20  # a file is about 1 to 10 MB (the edge cells' samples dominate)
HERE = Path(__file__).resolve().parent
# everything the sample points depend on besides the layout and k
SOURCES = (HERE / "cell_sampling.py", HERE.parent / "layout" / "geometry.py", HERE.parent / "layout" / "points.py")
_code_digest: str | None = None


def code_digest() -> str:
    global _code_digest
    if _code_digest is None:
        h = hashlib.sha256()
        for path in SOURCES:
            h.update(path.read_bytes())
        _code_digest = h.hexdigest()
    return _code_digest


class SamplesCache(NpzCache):
    what, rebuilt = "cell samples", "cell samples"

    def __init__(self, folder: Path | str | None = None, max_bytes: int = MAX_BYTES):
        super().__init__(folder if folder is not None else cache_root() / "cell_samples", max_bytes)

    def key(self, layout, k: int) -> str:
        digest = hashlib.sha256(layout.canonical.encode("ascii") + code_digest().encode()).hexdigest()
        return f"{layout.layout_id}-k{int(k)}-{digest}"

    def load(self, layout, k: int) -> CellSamples | None:
        key = self.key(layout, k)
        z = self.load_arrays(key, CellSamples.STORED)
        if z is None or _problem(z, layout) is not None:
            return None
        self.touch(key)
        return CellSamples(layout, k, stored=z)

    def store(self, samples: CellSamples) -> None:
        self.store_arrays(self.key(samples.layout, samples.k), samples.arrays())


def _problem(z: dict, layout) -> str | None:
    """Why the arrays cannot be a CellSamples of layout (None when they can): a file the key
    matches was written by this code, so this guards only against a file made by hand."""
    cells = layout.cells_total
    i64 = np.dtype(np.int64)
    shapes = {"den": (), "panel": (2,), "delta": (2,), "centres": (cells, 2), "regular": (cells,)}
    for name, shape in shapes.items():
        if z[name].shape != shape:
            return f"{name} has the shape {z[name].shape}"
    m, e, f = len(z["offsets"]), len(z["edge_cells"]), len(z["foreign"])
    shapes = {"offsets": (m, 2), "shares": (m,), "edge_mask": (e, m), "foreign": (f, 2),
              "foreign_shares": (f,), "foreign_cells": (f,)}
    for name, shape in shapes.items():
        if z[name].shape != shape:
            return f"{name} has the shape {z[name].shape}"
    types = {"den": i64, "panel": i64, "delta": i64, "offsets": i64, "centres": i64, "foreign": i64,
             "edge_cells": i64, "foreign_cells": i64, "regular": np.dtype(bool),
             "edge_mask": np.dtype(bool), "shares": np.dtype(np.float64),
             "foreign_shares": np.dtype(np.float64)}
    for name, t in types.items():
        if z[name].dtype != t:
            return f"{name} is {z[name].dtype}"
    for name in ("edge_cells", "foreign_cells"):
        if len(z[name]) and (z[name].min() < 0 or z[name].max() >= cells):
            return f"{name} names a cell the layout does not have"
    if m == 0 or int(z["den"]) <= 0:
        return "no samples"
    return None


_default: SamplesCache | None = None


def default_cache() -> SamplesCache:
    global _default
    if _default is None or _default.folder != cache_root() / "cell_samples":
        _default = SamplesCache()
    return _default


def cell_samples(layout, k: int, cache: SamplesCache | None | bool = True) -> CellSamples:
    """The CellSamples of layout for k: from the cache (True: the user's; a SamplesCache; None or
    False: none), else built and stored there."""
    if cache is True:
        cache = default_cache()
    if cache:
        found = cache.load(layout, k)
        if found is not None:
            return found
    samples = CellSamples(layout, k)
    if cache:
        cache.store(samples)
    return samples
