"""`python -m latpanel.sim.demo`: stream one picture to the simulated panel and take its picture.

Opens `sim://LAYOUT?baud=…` (an in-process simulated panel behind a paced UART), checks the panel's
layout id, resamples the picture onto the cells (area average over each Voronoi cell in linear
light, the picture covering the panel and centre-cropped), sends it as one RGB888 frame with the
Python codec, waits until the panel reports it on the LEDs, and writes side by side the source, the
panel as the simulator perceives it, and a square-grid panel with the same number of cells (the
comparison of the paper's Fig. 13).
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def resample_cells(layout, image_bgr: np.ndarray) -> np.ndarray:
    """(cells, 3) uint8 RGB: the area average of the picture over each cell, in linear light."""
    from ..resample import Resampler

    h, w = image_bgr.shape[:2]
    return Resampler(layout, w, h, fit="cover")(np.ascontiguousarray(image_bgr[:, :, ::-1]))


def square_grid(image_bgr: np.ndarray, cells: int, width: int, height: int) -> np.ndarray:
    """The picture on a square-pixel grid of about `cells` pixels of the panel's aspect, each the area
    average in linear light, drawn at width x height: what a conventional panel would show."""
    import cv2

    from ..resample import srgb
    from .output import fit_picture

    cols = max(1, round((cells * width / height) ** 0.5))
    rows = max(1, round(cells / cols))
    src = fit_picture(image_bgr, width, height)
    linear = cv2.LUT(src, srgb.DECODE_LUT)
    grid = srgb.encode8(cv2.resize(linear, (cols, rows), interpolation=cv2.INTER_AREA))
    return cv2.resize(grid, (width, height), interpolation=cv2.INTER_NEAREST)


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
        cells = resample_cells(layout, image)
        port, wire_bytes, seconds = stream_picture(f"sim://{args.layout}?baud={args.baud}", layout, cells)
        try:
            runner = port.runner
            pictures = Pictures(layout, args.scale)
            with runner.panel_lock:
                perceived = np.array(runner.panel.perceived_uint8(), np.uint8)
            panel = pictures.compose(perceived)
            width, height = pictures.painter.size
            source = fit_picture(image, width, height)
            grid = square_grid(image, layout.cells_total, width, height)
            write_png(args.output, beside(source, panel, grid, labels=[
                "source picture", f"simulated lattice panel: {layout.cells_total} Voronoi cells",
                f"square grid, {layout.cells_total} pixels"]))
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
