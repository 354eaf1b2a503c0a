"""Helpers for the streaming tests (no tests here): a nearest-sample stand-in for
latpanel.resample.Resampler used only while that package is missing, a transport over a SimRunner,
and a recorder of what the host wrote."""
from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np

from latpanel.protocol import Packet, StreamDecoder, decode_packet
from latpanel.protocol.constants import MsgType, PixelFormat
from latpanel.protocol.frames import pack_cells
from latpanel.stream.transport import Transport, TransportGone

ROOT = Path(__file__).resolve().parent.parent
HEX256 = ROOT / "hw_layouts" / "hex256.json"
QUAD1024 = ROOT / "hw_layouts" / "quad1024.json"
TOL = 10  # the simulator's perceived_uint8 reads a sent colour back within LUT rounding


class NearestResampler:
    """Test-only stand-in with the Resampler's call shape: the pixel under each cell centre."""

    def __init__(self, layout, src_w, src_h, fit="contain", **_):
        from latpanel.layout.geometry import centres, to_mm

        pw, ph = layout.panel_mm
        k = {"contain": min, "cover": max}.get(fit, min)(src_w / pw, src_h / ph)
        kx, ky = (src_w / pw, src_h / ph) if fit == "stretch" else (k, k)
        x0, y0 = (src_w - pw * kx) / 2, (src_h - ph * ky) / 2
        pts = np.array([to_mm(layout, p) for p in centres(layout)], dtype=float)
        self.u = np.clip(np.floor(x0 + pts[:, 0] * kx).astype(int), 0, src_w - 1)
        self.v = np.clip(np.floor(y0 + (ph - pts[:, 1]) * ky).astype(int), 0, src_h - 1)

    def __call__(self, img):
        return np.ascontiguousarray(img[self.v, self.u])


def resampler():
    """The real Resampler when latpanel.resample is there, else the stand-in."""
    try:
        from latpanel.resample import Resampler
    except ImportError:
        return NearestResampler
    return Resampler


class RunnerTransport(Transport):
    """A byte stream straight onto a SimRunner; raises TransportGone while its link is unplugged
    (like a USB-serial adapter that vanished), so the session's reconnect path runs."""

    kind = "test"

    def __init__(self, runner, name="runner", gone_when_unplugged=True):
        self.runner, self.name, self.gone_when_unplugged = runner, name, gone_when_unplugged
        self.closed = False

    def _check(self):
        if self.closed or (self.gone_when_unplugged and not self.runner.link.connected):
            raise TransportGone(f"{self.name}: device unplugged")

    def write(self, data):
        self._check()
        self.runner.write(data)

    def read(self, timeout):
        self._check()
        return self.runner.read(-1, timeout)

    def close(self):
        self.closed = True


class Written:
    """Decodes what a host wrote: the message types, in order."""

    def __init__(self):
        self.decoder = StreamDecoder(65535)
        self.types = []

    def feed(self, data):
        for ev in self.decoder.feed(bytes(data)):
            if isinstance(ev, Packet):
                self.types.append(MsgType(ev.type))

    @property
    def frame_packets(self):
        return [t for t in self.types if t in (MsgType.FRAME_DATA, MsgType.PRESENT)]


def crc(cells):
    return zlib.crc32(pack_cells(np.ascontiguousarray(cells, np.uint8), PixelFormat.RGB888))


def watch_panel(runner):
    """[(frame_id, perceived cells, (shown_frame_id, shown_frame_crc))] at every refresh that shows a
    frame: the refresh's frame id and picture, and the firmware's shown frame id and CRC at its end
    (one pair from one stats() call; the next frame may already be on by then)."""
    seen = []

    def obs(r, index, fid):
        if fid is not None:
            st = r.panel.stats()
            seen.append((fid, np.array(r.panel.perceived_uint8(), np.uint8),
                         (st["shown_frame_id"], st["shown_frame_crc"])))

    runner.add_observer(obs)
    return seen
