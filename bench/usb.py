"""Streaming over USB: frames per second that `latpanel stream`'s session gets into the simulated
panel through its USB device (the firmware's USB core in the simulator, `latpanel sim --usbip`),
over the USB/IP server's full-speed bus model (1 ms frames, at most 19 bulk packets of 64 bytes per
frame, NAK while the device has no free receive slot), on the vendor bulk interface, CDC and HID.

Everything runs in this process: the simulator's worker thread, the USB/IP server's threads and the
session, talking through a TCP socket on 127.0.0.1, as `latpanel stream --port usbip://…` does.
The source is quad1024 cells of a moving gradient, already resampled (the pipeline's cost is
bench/stream.py's); the session sends whenever a credit allows.
Figure: frames ACKed per second over --seconds. Reference, same run: the full-speed bulk limit
(19 x 64 bytes per 1 ms frame: 1 216 000 B/s, the pacing the server was given) divided by the wire
bytes per frame the session actually wrote, i.e. the frame rate the bus can carry at all. Goal:
ratio >= 0.9 for bulk and CDC (>= 300 fps for 1024 RGB cells). HID moves one 64-byte report (63
stream bytes) per bInterval (1 ms): its reference is that rate instead.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from benchlib import emit, record

ROOT = Path(__file__).resolve().parents[1]
HID_BYTES_PER_S = 63 / 0.001  # one report per 1 ms frame (the firmware's bInterval), 63 stream bytes


def measure(layout_path: Path, interface: str, seconds: float) -> dict:
    from latpanel.layout.load import load_layout
    from latpanel.sim import usbip_export
    from latpanel.sim.runner import SimRunner
    from latpanel.stream.session import Session
    from latpanel.stream.transport_usbip import open_usbip

    layout = load_layout(str(layout_path))
    n = layout.cells_total
    ramp = np.linspace(0, 255, n).astype(np.uint8)
    runner = SimRunner(str(layout_path), speed=1.0)
    server, url = usbip_export.start(runner, "127.0.0.1:0")
    runner.start()
    try:
        s = Session(lambda: open_usbip(f"{url}?interface={interface}"), layout.layout_id, n, keepalive_s=None)
        s.open()
        try:
            def run(until: float, k: int) -> int:
                while time.monotonic() < until:
                    if s.can_send():
                        s.submit(np.stack([np.roll(ramp, k), np.roll(ramp, 2 * k), ramp[::-1]], axis=1))
                        k += 1
                    s.pump(time.monotonic() + 0.0005)
                return k

            k = run(time.monotonic() + 0.3, 0)  # warm-up: both frame buffers in use
            acked0, sent0, bytes0, t0 = s.frames_acked, s.frames_sent, s.bytes_written, time.monotonic()
            run(t0 + seconds, k)
            elapsed = time.monotonic() - t0
            acked, sent, nbytes = s.frames_acked - acked0, s.frames_sent - sent0, s.bytes_written - bytes0
        finally:
            s.close(black=False)
        return {"fps": acked / elapsed, "bytes_per_frame": nbytes / max(1, sent),
                "bulk_limit": server.pacing.bulk_bytes_per_second()}
    finally:
        server.close()
        runner.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layout", default="quad1024", help="a layout in hw_layouts/ (default quad1024)")
    ap.add_argument("--interfaces", default="bulk,cdc,hid", help="comma-separated: bulk, cdc, hid")
    ap.add_argument("--seconds", type=float, default=3.0, help="length of each timed run (default 3)")
    ap.add_argument("--json", action="store_true", help="print the records as JSON")
    args = ap.parse_args()
    path = ROOT / "hw_layouts" / f"{args.layout}.json"
    records = []
    for interface in args.interfaces.split(","):
        m = measure(path, interface, args.seconds)
        if interface == "hid":
            limit, what = HID_BYTES_PER_S, "one 63-byte HID report per 1 ms frame"
        else:
            limit, what = m["bulk_limit"], "full-speed bulk limit (19 x 64 B per 1 ms frame)"
        limit_fps = limit / m["bytes_per_frame"]
        records.append(record(f"usb_fps_{args.layout}_{interface}", m["fps"], "frames/s",
                              f"{what} fps ({m['bytes_per_frame']:.0f} wire bytes/frame)", limit_fps,
                              m["fps"] / limit_fps))
    emit(records, args.json)


if __name__ == "__main__":
    main()
