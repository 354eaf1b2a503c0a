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
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..user_cache import cache_root
from .operator import FLOAT_ARRAYS, INDEX_ARRAYS, AreaOperator

FORMAT = 1  # bump whenever the arrays, or the geometry or coverage that make them, change
MAX_BYTES = 256 * 2 ** 20
STALE_TEMP_S = 3600  # temporary files older than this were left by a process that died


class OperatorCache:
    def __init__(self, folder: Path | str | None = None, max_bytes: int = MAX_BYTES):
        self.folder = Path(folder) if folder is not None else cache_root() / "operators"
        self.max_bytes = max_bytes
        self._warned = False

    def key(self, layout, width: int, height: int, fit: str, rotate: int, mirror, mode: str) -> str:
        digest = hashlib.sha256(layout.canonical.encode("ascii")).hexdigest()
        return f"{layout.layout_id}-{width}x{height}-{fit}-r{rotate}-{mirror or 'none'}-{mode}-v{FORMAT}-{digest}"

    def path(self, key: str) -> Path:
        return self.folder / (key.rsplit("-", 1)[0] + ".npz")  # the digest only inside the file

    def load(self, key: str, cells: int) -> AreaOperator | None:
        """The stored operator for key, or None (missing, unreadable, corrupt, another key)."""
        path = self.path(key)
        try:
            with np.load(path, allow_pickle=False) as z:
                if set(z.files) != {"key", "size", *INDEX_ARRAYS, *FLOAT_ARRAYS} or str(z["key"]) != key:
                    return None
                width, height = (int(v) for v in z["size"])
                op = AreaOperator(width, height, **{k: z[k] for k in INDEX_ARRAYS + FLOAT_ARRAYS})
        except FileNotFoundError:
            return None
        except Exception:  # noqa: BLE001 - any unreadable file (bad zip, CRC, header, dtype) is a miss
            return None
        if op.problem(cells) is not None:
            return None
        try:
            os.utime(path)  # most recently used: evicted last
        except OSError:
            pass
        return op

    def store(self, key: str, op: AreaOperator) -> None:
        """Write op under key (atomically), then trim the folder; a failure only warns."""
        path = self.path(key)
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.{time.monotonic_ns()}.tmp")
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            with open(tmp, "xb") as f:
                np.savez(f, key=np.array(key), size=np.array([op.width, op.height], np.int64), **op.arrays())
            os.replace(tmp, path)
        except OSError as exc:
            self._warn(f"cannot write the operator cache {self.folder}: {exc.strerror or exc}")
            try:
                tmp.unlink()
            except OSError:
                pass
            return
        self.trim(keep=path)

    def trim(self, keep: Path | None = None) -> None:
        """Delete the least recently used operators beyond max_bytes (never `keep`), and temporary
        files left behind by processes that died."""
        entries, total, now = [], 0, time.time()
        try:
            names = list(os.scandir(self.folder))
        except OSError:
            return
        for e in names:
            try:
                st = e.stat()
            except OSError:
                continue  # removed meanwhile by another process
            if e.name.endswith(".tmp"):
                if now - st.st_mtime > STALE_TEMP_S:
                    _unlink(e.path)
            elif e.name.endswith(".npz"):
                entries.append((st.st_mtime, e.path, st.st_size))
                total += st.st_size
        for _, p, size in sorted(entries):
            if total <= self.max_bytes:
                break
            if keep is not None and Path(p) == keep:
                continue
            _unlink(p)
            total -= size

    def _warn(self, text: str) -> None:
        if not self._warned:
            print(f"latpanel: warning: {text}; operators are rebuilt each run", file=sys.stderr)
            self._warned = True


def _unlink(path) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


_default: OperatorCache | None = None


def default_cache() -> OperatorCache:
    """The cache in the user's cache folder, made on first use (LATPANEL_CACHE_DIR read then)."""
    global _default
    if _default is None or _default.folder != cache_root() / "operators":
        _default = OperatorCache()
    return _default
