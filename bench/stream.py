"""Streaming end to end: frames per second that `latpanel stream`'s pipeline (source picture ->
Resampler -> RGB888 frame -> credits -> link) gets into the simulated panel, quad1024 over a 2 Mbaud
link and hex256 over 4 Mbaud (a small panel at a fast link: where reply latency shows, issue 14's
goal >= 90 %), the latter also through `latpanel sim`'s pty in its own process as a user runs it;
as a share of the frame rate that link can carry at all; and the host's CPU time per frame.

The source is a 320 x 240 picture that moves by one pixel per frame (np.roll of a gradient), so
every frame is resampled anew. The session sends whenever a credit allows (no frame-rate limit),
into `sim://LAYOUT?baud=B` (the simulator runs in this process, in its own thread).
Figure 1: frames ACKed per second over --seconds. Reference, same run: B / 10 bytes/s (8N1) /
the wire bytes per frame the session actually wrote (FRAME_DATA + PRESENT + COBS + CRCs +
delimiters, and the few GET_STATS/flush bytes, averaged). Goal: ratio >= 0.95.
Figure 2: host CPU time per frame (thread_time of the streaming thread: resampling, encoding,
flow control; not the simulator's thread). Reference: the frame period at the link's frame rate;
the ratio is the share of one core the host needs to keep the link full.
"""
from __future__ import annotations

import argparse
import contextlib
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from benchlib import emit, record

ROOT = Path(__file__).resolve().parents[1]
BAUD = 2_000_000


def measure(layout_path: Path, seconds: float, baud: int, port: str | None = None) -> dict:
    from latpanel.layout.load import load_layout
    from latpanel.stream.pipeline import ToCells
    from latpanel.stream.session import Session
    from latpanel.stream.transport import SerialTransport

    layout = load_layout(str(layout_path))
    to_cells = ToCells(layout, "contain")
    x = np.linspace(0, 255, 320)
    base = np.stack([np.broadcast_to(x, (240, 320)), np.broadcast_to(x[::-1], (240, 320)),
                     np.broadcast_to(np.linspace(0, 255, 240)[:, None], (240, 320))], axis=2).astype(np.uint8)
    to_cells(base, "image")  # build the resampling operator outside the timed run
    s = Session(lambda: SerialTransport(port or f"sim://{layout_path}?baud={baud}"), layout.layout_id, layout.cells_total,
                keepalive_s=None)
    s.open()
    try:
        k = 0
        # warm-up: fill the pipe
        t_end = time.monotonic() + 0.2
        while time.monotonic() < t_end:
            if s.can_send():
                s.submit(to_cells(np.roll(base, k, axis=1), "image"))
                k += 1
            s.pump(time.monotonic() + 0.0005)
        acked0, sent0, bytes0 = s.frames_acked, s.frames_sent, s.bytes_written
        cpu0, t0 = time.thread_time(), time.monotonic()
        t_end = t0 + seconds
        while time.monotonic() < t_end:
            if s.can_send():
                s.submit(to_cells(np.roll(base, k, axis=1), "image"))
                k += 1
            s.pump(time.monotonic() + 0.0005)
        cpu, elapsed = time.thread_time() - cpu0, time.monotonic() - t0
        acked, sent, nbytes = s.frames_acked - acked0, s.frames_sent - sent0, s.bytes_written - bytes0
        naks = dict(s.naks)
    finally:
        s.close(black=False)
    return {"fps": acked / elapsed, "bytes_per_frame": nbytes / max(1, sent), "cpu_per_frame": cpu / max(1, sent),
            "naks": naks}


@contextlib.contextmanager
def latpanel_sim(layout_path: Path, baud: int):
    """`latpanel sim` in its own process, as a user starts it: its pty (the first stdout line)."""
    sim = subprocess.Popen([sys.executable, "-m", "latpanel", "sim", "--layout", str(layout_path), "--baud", str(baud)],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        ready, _, _ = select.select([sim.stdout], [], [], 60)
        pty = sim.stdout.readline().strip() if ready else ""
        if not pty.startswith("/dev/"):
            raise SystemExit(f"latpanel sim printed no pty: {pty!r}")
        yield pty
    finally:
        sim.terminate()
        sim.wait(timeout=60)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layout", default=None,
                    help="one layout in hw_layouts/ (default: quad1024 at 2 Mbaud, then hex256 at 4 Mbaud)")
    ap.add_argument("--baud", type=int, default=BAUD, help="with --layout: the link's baud (default 2000000)")
    ap.add_argument("--seconds", type=float, default=3.0, help="length of each timed run (default 3)")
    ap.add_argument("--json", action="store_true", help="print the records as JSON")
    args = ap.parse_args()
    runs = [(args.layout, args.baud, False)] if args.layout else \
        [("quad1024", BAUD, False), ("hex256", 4_000_000, False), ("hex256", 4_000_000, True)]
    records = []
    for layout, baud, through_pty in runs:
        path = ROOT / "hw_layouts" / f"{layout}.json"
        if through_pty:
            with latpanel_sim(path, baud) as pty:
                m = measure(path, args.seconds, baud, pty)
        else:
            m = measure(path, args.seconds, baud)
        link_fps = baud / 10 / m["bytes_per_frame"]
        mbaud = f"{baud / 1e6:g} Mbaud"
        name = f"{layout}_{mbaud.replace(' ', '').lower()}" + ("_pty" if through_pty else "")
        records += [
            record(f"stream_fps_{name}", m["fps"], "frames/s",
                   f"{mbaud} link fps ({m['bytes_per_frame']:.0f} wire bytes/frame)", link_fps, m["fps"] / link_fps),
            record(f"stream_host_cpu_per_frame_{name}", m["cpu_per_frame"] * 1000,
                   "ms", "frame period at the link's fps", 1000 / link_fps, m["cpu_per_frame"] * link_fps)]
    emit(records, args.json)


if __name__ == "__main__":
    main()
