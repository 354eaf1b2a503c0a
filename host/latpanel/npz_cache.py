"""Arrays kept on disk between runs, one .npz file per key in a folder of the user cache: what the
resampling operators (resample/cache.py) and the cells' sample points (paper/samples_cache.py)
are stored as. Everything in it can always be rebuilt, so every failure is a miss, never an error.

A file is named after its key without the key's last part (a digest, e.g. of the layout's canonical
form), and holds the full key; it is used only when that matches. Files are written to a temporary
name and renamed into place, so a reader sees a whole file or none, and two processes storing the
same entry both leave a valid one. A file that cannot be read, is truncated or corrupt (the zip
members carry CRCs) or holds other arrays is a miss. Each use touches the file; beyond max_bytes the
least recently used go.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

STALE_TEMP_S = 3600  # temporary files older than this were left by a process that died


class NpzCache:
    what, rebuilt = "npz", "entries"  # how the warning names the cache and what is rebuilt

    def __init__(self, folder: Path | str, max_bytes: int):
        self.folder = Path(folder)
        self.max_bytes = max_bytes
        self._warned = False

    def path(self, key: str) -> Path:
        return self.folder / (key.rsplit("-", 1)[0] + ".npz")  # the digest only inside the file

    def load_arrays(self, key: str, names) -> dict | None:
        """The arrays stored under key, exactly the set `names` (plus the key), or None."""
        path = self.path(key)
        try:
            with np.load(path, allow_pickle=False) as z:
                if set(z.files) != {"key", *names} or str(z["key"]) != key:
                    return None
                arrays = {name: z[name] for name in names}
        except FileNotFoundError:
            return None
        except Exception:  # noqa: BLE001 - any unreadable file (bad zip, CRC, header, dtype) is a miss
            return None
        return arrays

    def touch(self, key: str) -> None:
        """Mark key's file the most recently used: evicted last."""
        try:
            os.utime(self.path(key))
        except OSError:
            pass

    def store_arrays(self, key: str, arrays: dict) -> None:
        """Write the arrays under key (atomically), then trim the folder; a failure only warns."""
        path = self.path(key)
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.{time.monotonic_ns()}.tmp")
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            with open(tmp, "xb") as f:
                np.savez(f, key=np.array(key), **arrays)
            os.replace(tmp, path)
        except OSError as exc:
            self._warn(f"cannot write the {self.what} cache {self.folder}: {exc.strerror or exc}")
            _unlink(tmp)
            return
        self.trim(keep=path)

    def trim(self, keep: Path | None = None) -> None:
        """Delete the least recently used files beyond max_bytes (never `keep`), and temporary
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
            print(f"latpanel: warning: {text}; {self.rebuilt} are rebuilt each run", file=sys.stderr)
            self._warned = True


def _unlink(path) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass
