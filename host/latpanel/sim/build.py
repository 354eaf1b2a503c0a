"""The simulator library for a layout: the firmware core (the components of firmware/components.json's
sim_library target) and the simulator's engine and virtual board, compiled with the lp_layout.h
generated from the layout, into the user cache (latpanel.cbuild). A checkout and an installed
package build it the same way, from the sources latpanel.resources finds; the header comes from
the same generator as `latpanel layout export --format c`, so a changed layout or generator gives
a new library."""
from __future__ import annotations

import json
import os
from pathlib import Path

from ..cbuild import shared_library
from ..errors import RuntimeFailure
from ..resources import data_path, installed

TARGET = "sim_library"


def target_files(target: str) -> tuple[list[Path], list[Path]]:
    """(sources, include folders) of a target of firmware/components.json, in its order."""
    spec = json.loads(data_path("firmware", "components.json").read_text(encoding="utf-8"))
    sources: list[Path] = []
    include: list[Path] = []
    for component in spec["targets"][target]:
        entry = spec["components"][component]
        sources += [data_path(*s.split("/")) for s in entry["sources"]]
        include += [d for d in (data_path(*i.split("/")) for i in entry["include"]) if d not in include]
    return sources, include


def sim_library(layout_path: str | os.PathLike) -> Path:
    """The library's path, built first when the cache does not hold it. LayoutInvalid for a file
    that is not a valid layout, FileNotFoundError for a missing one, RuntimeFailure when the build
    fails."""
    from ..layout.export_c import header
    from ..layout.load import load_layout

    path = Path(layout_path)
    if not path.is_file():
        raise FileNotFoundError(f"layout file {layout_path} not found")
    layout = load_layout(str(path))
    sources, include = target_files(TARGET)
    try:
        return shared_library("lpsim", sources, include, {"lp_layout.h": header(layout)},
                              what=f"the simulator library for {path.name}", strict=not installed())
    except RuntimeFailure:
        raise
    except OSError as exc:
        raise RuntimeFailure(f"building the simulator library for {path.name} failed: {exc}") from exc
