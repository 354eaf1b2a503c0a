"""Where the files latpanel reads at run time live: the layout schema and shipped layouts, the
firmware and simulator C sources the simulator library is compiled from, the board's memory map.

An installed package carries them in latpanel/_data/ (setup.py copies them there when the wheel is
built, from the same folders of the repository); a checkout (an editable install) reads them where
they are, at the repository's top level. Nothing else in the package knows which of the two it is.
"""
from __future__ import annotations

from pathlib import Path

PACKAGE_DATA = Path(__file__).resolve().parent / "_data"
CHECKOUT = Path(__file__).resolve().parents[2]  # host/latpanel/resources.py -> the repository


def installed() -> bool:
    """True for an installed package (its data folder exists), False in a checkout."""
    return PACKAGE_DATA.is_dir()


def data_path(*parts: str) -> Path:
    """A file or folder of the repository's top level (`data_path("hw_layouts", "hex256.json")`),
    from the installed package's copy or from the checkout."""
    return (PACKAGE_DATA if installed() else CHECKOUT).joinpath(*parts)
