"""The latpanel cache folder: things worth keeping between runs that can always be rebuilt
(resampling operators, layouts already validated). Deleting it is always safe."""
from __future__ import annotations

import os
from pathlib import Path

ENV = "LATPANEL_CACHE_DIR"


def cache_root() -> Path:
    """$LATPANEL_CACHE_DIR, else the platform's user cache folder (~/.cache/latpanel on Linux)."""
    env = os.environ.get(ENV)
    if env:
        return Path(env).expanduser()
    from platformdirs import user_cache_dir

    return Path(user_cache_dir("latpanel", appauthor=False))
