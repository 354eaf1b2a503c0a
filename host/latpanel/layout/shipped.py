"""The layouts latpanel ships (hw_layouts/*.json, installed with the package), and layout arguments
given by name: `--layout quad1024` is the shipped quad1024.json wherever the command runs, unless a
file of that name is in the way (a path always means the file)."""
from __future__ import annotations

import os
from pathlib import Path

from ..resources import data_path


def shipped() -> dict[str, Path]:
    """{name: path} of the shipped layouts, by name."""
    return {p.stem: p for p in sorted(data_path("hw_layouts").glob("*.json"))}


def resolve(arg: str) -> str:
    """The layout file an argument names: itself when such a file exists or it has a folder part;
    else the shipped layout of that name (with or without .json); else itself (whoever opens it
    reports the missing file)."""
    if os.path.exists(arg) or os.sep in arg or (os.altsep and os.altsep in arg):
        return arg
    name = arg[:-5] if arg.endswith(".json") else arg
    path = shipped().get(name)
    return str(path) if path is not None else arg
