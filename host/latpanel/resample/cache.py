"""Area operators kept on disk, so `latpanel stream` does not rebuild one it built before.

One .npz file per operator in the user cache folder (platformdirs: ~/.cache/latpanel/operators on
Linux; LATPANEL_CACHE_DIR=DIR puts it in DIR/operators), named after what it depends on: the layout
id, the source size, fit, rotation, mirror, mode and FORMAT. The file also holds the full key (with
the SHA-256 of the layout's canonical form, not just its 32-bit id) and is used only when that key
matches. Files are written to a temporary name and renamed into place, so a reader sees a whole file
or none, and two processes storing the same operator both leave a valid one. A file that cannot be
read, is truncated or corrupt (the zip members carry CRCs), or whose indexes do not fit the frame is
ignored and rebuilt. Each use touches the file; beyond MAX_BYTES the least recently used go.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from ..npz_cache import NpzCache
from ..user_cache import cache_root
from .operator import FLOAT_ARRAYS, INDEX_ARRAYS, AreaOperator

FORMAT = 1  # bump whenever the arrays, or the geometry or coverage that make them, change
MAX_BYTES = 256 * 2 ** 20


class OperatorCache(NpzCache):
    what, rebuilt = "operator", "operators"

    def __init__(self, folder: Path | str | None = None, max_bytes: int = MAX_BYTES):
        super().__init__(folder if folder is not None else cache_root() / "operators", max_bytes)

    def key(self, layout, width: int, height: int, fit: str, rotate: int, mirror, mode: str) -> str:
        digest = hashlib.sha256(layout.canonical.encode("ascii")).hexdigest()
        return f"{layout.layout_id}-{width}x{height}-{fit}-r{rotate}-{mirror or 'none'}-{mode}-v{FORMAT}-{digest}"

    def load(self, key: str, cells: int) -> AreaOperator | None:
        """The stored operator for key, or None (missing, unreadable, corrupt, another key)."""
        z = self.load_arrays(key, ("size", *INDEX_ARRAYS, *FLOAT_ARRAYS))
        if z is None:
            return None
        try:
            width, height = (int(v) for v in z["size"])
            op = AreaOperator(width, height, **{k: z[k] for k in INDEX_ARRAYS + FLOAT_ARRAYS})
        except Exception:  # noqa: BLE001 - arrays of the wrong shape or type are a miss
            return None
        if op.problem(cells) is not None:
            return None
        self.touch(key)
        return op

    def store(self, key: str, op: AreaOperator) -> None:
        """Write op under key (atomically), then trim the folder; a failure only warns."""
        self.store_arrays(key, {"size": np.array([op.width, op.height], np.int64), **op.arrays()})


_default: OperatorCache | None = None


def default_cache() -> OperatorCache:
    """The cache in the user's cache folder, made on first use (LATPANEL_CACHE_DIR read then)."""
    global _default
    if _default is None or _default.folder != cache_root() / "operators":
        _default = OperatorCache()
    return _default
