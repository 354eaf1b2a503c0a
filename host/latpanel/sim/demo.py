"""`python -m latpanel.sim.demo`: stream one picture to the simulated panel and take its picture.

Opens `sim://LAYOUT?baud=…` (an in-process simulated panel behind a paced UART), checks the panel's
layout id, samples the picture at the cell centres (the nearest pixel of the picture scaled to
cover the panel and centre-cropped; issue 6 brings area-averaged resampling over each Voronoi
cell), sends it as one RGB888 frame with the Python codec, waits until the panel reports it on the
LEDs, and writes the perceived panel at physical scale beside the source picture.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def sample_at_centres(layout, image_bgr: np.ndarray) -> np.ndarray:
    """(cells, 3) uint8 RGB: for each cell the nearest pixel of the picture, scaled (conceptually)
    to cover the panel and centre-cropped, like output.fit_picture."""
    from ..layout.geometry import centres, to_mm

    pw, ph = layout.panel_mm
    h, w = image_bgr.shape[:2]
    k = max(w / pw, h / ph)  # picture px per panel mm
    x0, y0 = (w - pw * k) / 2, (h - ph * k) / 2
    pts = np.array([to_mm(layout, p) for p in centres(layout)])
    u = np.clip(np.floor(x0 + pts[:, 0] * k).astype(int), 0, w - 1)
    v = np.clip(np.floor(y0 + (ph - pts[:, 1]) * k).astype(int), 0, h - 1)
    return np.ascontiguousarray(image_bgr[v, u, ::-1])


def stream_picture(url: str, layout, cells: np.ndarray, timeout: float = 10.0):
    """Send one frame through url; return the open port once the panel shows it (caller closes)."""
    import serial

    from . import serial_url  # noqa: F401  (registers sim://)
    from ..errors import RuntimeFailure
    from ..protocol import PROTOCOL_VERSION, Packet, StreamDecoder, decode_packet, wire
    from ..protocol.constants import PixelFormat
    from ..protocol.frames import frame_packets
    from ..protocol.messages import Credit, GetStats, Hello, Info, Nak, Stats

    port = serial.serial_for_url(url, timeout=0.05)
    decoder = StreamDecoder(1024)
    deadline = time.monotonic() + timeout

    def replies():
        while time.monotonic() < deadline:
            for ev in decoder.feed(port.read(4096)):
                if isinstance(ev, Packet):
                    yield decode_packet(ev)
        raise RuntimeFailure(f"no answer from {url} within {timeout:g} s")

    port.write(b"\x00" + wire(Hello(PROTOCOL_VERSION), 0))
    info = next(m for m in replies() if isinstance(m, Info))
    if f"{info.layout_id:08x}" != layout.layout_id:
        raise RuntimeFailure(f"the panel's layout id {info.layout_id:08x} is not {layout.layout_id}")
    frame_id = 1
    seq = 1
    out = b""
    for msg in frame_packets(frame_id, cells, PixelFormat.RGB888, info.max_payload):
        out += wire(msg, seq)
        seq += 1
    t0 = time.monotonic()
    port.write(out)
    next_poll = t0 + 0.5
    for msg in replies():
        if isinstance(msg, Nak):
            raise RuntimeFailure(f"the panel refused the frame: NAK error {msg.error}")
        shown = (isinstance(msg, Credit) and msg.shown_frame_id == frame_id) or \
                (isinstance(msg, Stats) and msg.shown_frame_id == frame_id)
        if shown:
            return port, len(out), time.monotonic() - t0
        if time.monotonic() > next_poll:  # a lost CREDIT: ask (SPEC section 4)
            port.write(wire(GetStats(), seq))
            seq += 1
            next_poll = time.monotonic() + 0.5
    raise AssertionError("unreachable")


def main(argv=None) -> int:
    import cv2

    from ..errors import RuntimeFailure, UserError
    from ..layout.load import load_layout
    from .output import Pictures, beside, fit_picture, write_png

    ap = argparse.ArgumentParser(prog="python -m latpanel.sim.demo", description=__doc__.splitlines()[0])
    ap.add_argument("--layout", required=True, metavar="FILE", help="the panel's layout file")
    ap.add_argument("--image", required=True, metavar="FILE", help="the picture to show")
    ap.add_argument("-o", "--output", required=True, metavar="FILE.png", help="the picture to write")
    ap.add_argument("--baud", type=int, default=4_000_000, help="simulated UART baud rate (default 4000000)")
    ap.add_argument("--scale", type=float, default=2.0, help="picture scale, px per mm (default 2)")
    args = ap.parse_args(argv)
    try:
        layout = load_layout(args.layout)
        image = cv2.imread(args.image, cv2.IMREAD_COLOR)
        if image is None:
            raise UserError(f"{args.image}: not a readable picture")
        cells = sample_at_centres(layout, image)
        port, wire_bytes, seconds = stream_picture(f"sim://{args.layout}?baud={args.baud}", layout, cells)
        try:
            runner = port.runner
            pictures = Pictures(layout, args.scale)
            with runner.panel_lock:
                perceived = np.array(runner.panel.perceived_uint8(), np.uint8)
            panel = pictures.compose(perceived)
            source = fit_picture(image, *pictures.painter.size)
            write_png(args.output, beside(source, panel, labels=[
                "source picture", f"simulated panel: {layout.cells_total} cells, nearest sample at centres"]))
        finally:
            port.close()
    except (UserError, RuntimeFailure) as exc:
        print(f"latpanel sim demo: error: {exc}", file=sys.stderr)
        return exc.exit_status
    err = int(np.abs(perceived.astype(int) - cells.astype(int)).max())
    print(f"streamed one frame ({wire_bytes} wire bytes) at {args.baud} baud; on the LEDs after {seconds:.2f} s "
          f"wall time; perceived vs sent: max difference {err}/255 (LUT rounding); wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
