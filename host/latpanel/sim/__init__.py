"""The software panel: the real firmware core on the host port with a virtual board.

    engine  SimPanel: the firmware and the virtual board as a ctypes-loaded shared library
    build   that library for a layout, compiled into the user cache on first use
    board   the virtual board's description, computed from a layout file

Submodules are imported explicitly (`from latpanel.sim.engine import SimPanel`), so importing the
package builds nothing and loads no library.
"""

# `sim://` URLs for pyserial: registered on import (pyserial looks for latpanel.sim.protocol_sim).
from . import serial_url  # noqa: E402,F401
