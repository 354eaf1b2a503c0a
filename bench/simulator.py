"""Simulator speed: frames per second that the simulated panel takes in and shows, against the
frame rate a host can stream over a 4 Mbaud link.

For each size (--sizes, default 1024 and 4096 cells; 256 is hw_layouts/hex256.json, 1024
hw_layouts/quad1024.json, larger ones a layout of 2 x 2 modules of size/4 cells made with
`latpanel layout new` in a temporary directory) the script starts a SimPanel behind the link model
(latpanel.sim.runner.SimRunner, unpaced link, stepped synchronously in slices of virtual time),
asks HELLO for max_payload, and times --frames frames (seeded random RGB888, encoded with the
Python codec beforehand): write the frame's wire bytes, step until the panel's frames_shown counts
it. Figure: simulated frames per wall-clock second (best of 3). Reference, computed in the same
run: the frames per second a 4 Mbaud 8N1 link carries, 400 kB/s / the frame's wire bytes.
ratio = simulated fps / link fps (>= 1: the simulator keeps up with a real link in real time).
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from benchlib import best_of, emit, record

from latpanel.protocol import Packet, StreamDecoder, decode_packet, wire
from latpanel.protocol.constants import PixelFormat
from latpanel.protocol.frames import frame_packets
from latpanel.protocol.messages import Hello, Info

ROOT = Path(__file__).resolve().parents[1]
LINK_BYTES_PER_S = 4_000_000 / 10  # 4 Mbaud, 8N1
KNOWN = {256: ROOT / "hw_layouts" / "hex256.json", 1024: ROOT / "hw_layouts" / "quad1024.json"}
STEP_NS = 250_000


def layout_for(cells: int, tmp: Path) -> Path:
    if cells in KNOWN:
        return KNOWN[cells]
    if cells % 4 or cells // 4 & (cells // 4 - 1):
        raise SystemExit(f"bench/simulator.py: {cells} cells is not 4 x a power of two")
    path = tmp / f"bench{cells}.json"
    subprocess.run([sys.executable, "-m", "latpanel", "layout", "new", f"bench{cells}", "--cells", str(cells // 4),
                    "--modules", "2x2", "--module-size", "160x160", "-o", str(path)], check=True, cwd=ROOT,
                   capture_output=True)
    return path


def measure(layout: Path, frames: int) -> tuple[float, int]:
    from latpanel.sim.runner import SimRunner

    runner = SimRunner(str(layout), None, slice_ns=STEP_NS)
    try:
        panel = runner.panel
        runner.write(b"\x00" + wire(Hello(1), 0))
        runner.step(2_000_000)
        info = next(decode_packet(e) for e in StreamDecoder(1024).feed(runner.read(-1))
                    if isinstance(e, Packet) and e.type == Info.TYPE)
        cells = info.cells_per_module * info.module_count
        rng = np.random.default_rng(1)
        streams = []
        seq = 1
        for k in range(frames):
            msgs = frame_packets(k, rng.integers(0, 256, (cells, 3), dtype=np.uint8), PixelFormat.RGB888,
                                 info.max_payload)
            streams.append(b"".join(wire(m, (seq + j) & 0xFFFF) for j, m in enumerate(msgs)))
            seq += len(msgs)

        def run():
            for data in streams:
                shown = panel.stats()["frames_shown"]
                runner.write(data)
                for _ in range(100_000):
                    runner.step(STEP_NS)
                    runner.read(-1)
                    if panel.stats()["frames_shown"] > shown:
                        break
                else:
                    raise SystemExit("bench/simulator.py: the panel does not show the frames")

        seconds = best_of(run)
        return frames / seconds, len(streams[0])
    finally:
        runner.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1024,4096", help="cell counts, comma-separated (default 1024,4096)")
    ap.add_argument("--frames", type=int, default=50, help="frames per timed run (default 50)")
    ap.add_argument("--json", action="store_true", help="print the records as JSON")
    args = ap.parse_args()
    records = []
    with tempfile.TemporaryDirectory() as tmp:
        for cells in (int(s) for s in args.sizes.split(",")):
            fps, wire_bytes = measure(layout_for(cells, Path(tmp)), args.frames)
            link_fps = LINK_BYTES_PER_S / wire_bytes
            records.append(record(f"simulated_fps_{cells}_cells", fps, "frames/s",
                                  f"4 Mbaud link fps ({wire_bytes} wire bytes/frame)", link_fps, fps / link_fps))
    emit(records, args.json)


if __name__ == "__main__":
    main()
