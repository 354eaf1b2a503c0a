"""Streaming into the emulated STM32F405 (latpanel.emu): frames per second of emulated time over
the board's USART1, next to the frame rate the 2 Mbaud link could carry, the panel's own error
counts, and the wall time the emulation took.

For each layout, `make firmware BOARD=stm32f4` gives latpanel-full.bin, which `sim://LAYOUT?chip=
stm32f4&image=…&speed=0` runs as fast as the emulator can. A Session (the one `latpanel stream`
uses) whose clock is the board's emulated clock streams moving colour bars, a new frame whenever a
credit allows, for --frames frames. Figure: frames ACKed per emulated second. Reference, same run:
LP_STM32_BAUD (firmware/ports/stm32f4/link.c) / 10 bits per byte (8N1) / the wire bytes per frame
the session wrote: what the link carries at its baud. Also printed: the panel's STATS over the run
(crc, framing, NAKs sent), the NAKs the host got, and emulated seconds per wall second (the
emulator's speed with the scan running; issue 13 asks for a 60-frame quad1024 stream in 10 s of
wall time, i.e. 0.1 emulated seconds per wall second), and per second of this process's CPU time
(which a machine busy with other work does not halve); the line above the figures also gives the
emulated CPU's instructions per second of wall time (while streaming it sleeps much of the time:
bench/emu_engine.py measures the CPU's speed on code that only computes).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from benchlib import emit, record
from qemu_stream import build, firmware_baud, link_record, stream_bars

ROOT = Path(__file__).resolve().parents[1]


def measure(layout: str, build_dir: Path, frames: int) -> dict:
    import latpanel.sim.serial_url  # noqa: F401  (registers sim://)
    from latpanel.layout.load import load_layout
    from latpanel.stream.session import Session
    from latpanel.stream.transport import SerialTransport

    image = build(layout, build_dir)
    path = ROOT / "hw_layouts" / f"{layout}.json"
    lay = load_layout(str(path))
    url = f"sim://{path}?chip=stm32f4&image={image}&speed=0"
    holder = {}

    def open_transport():
        t = SerialTransport(url)
        holder["runner"] = t.serial.runner
        return t

    runner_clock = lambda: holder["runner"].now_ns / 1e9 if holder.get("runner") else 0.0  # noqa: E731
    s = Session(open_transport, lay.layout_id, lay.cells_total, hello_timeout=1.0, keepalive_s=None,
                reconnect=False, clock=runner_clock)
    s.open()
    try:
        w0, c0 = time.monotonic(), time.process_time()
        acked0 = s.frames_acked
        instructions = lambda: holder["runner"].panel.chip.machine.instructions  # noqa: E731
        i0 = instructions()

        def going(t0: float) -> bool:
            if s.clock() - t0 > 10.0:
                raise SystemExit(f"{layout}: {s.frames_acked - acked0} of {frames} frames ACKed in 10 emulated s")
            return s.frames_acked - acked0 < frames

        m = stream_bars(s, lay.cells_total, going, 1.0, f"{layout} on the emulated board")
        m["wall_s"] = time.monotonic() - w0
        m["cpu_s"] = time.process_time() - c0  # this process's CPU: what a busy machine does not halve
        m["instructions"] = instructions() - i0
    finally:
        s.close(black=False)
    return m


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layouts", default="hex256,quad1024", help="layouts in hw_layouts/ (default hex256,quad1024)")
    ap.add_argument("--frames", type=int, default=10, help="frames ACKed per layout (default 10)")
    ap.add_argument("--build-dir", type=Path, default=None,
                    help="make's BUILD (default: a new temporary directory, removed at the end)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    baud = firmware_baud()
    with tempfile.TemporaryDirectory(prefix="emu_stream-") as temp:
        build_dir = args.build_dir.resolve() if args.build_dir else Path(temp)
        results = []
        for layout in args.layouts.split(","):
            print(f"{layout}: streaming {args.frames} frames into the emulated board ...", file=sys.stderr, flush=True)
            results.append((layout, measure(layout, build_dir, args.frames)))
    records = []
    for layout, m in results:
        records.append(link_record(f"emu_stream_fps_{layout}", m, baud, "frames/emulated s"))
        records.append(record(f"emu_speed_streaming_{layout}", m["seconds"] / m["wall_s"], "emulated s/wall s",
                              "real time", 1.0, m["seconds"] / m["wall_s"]))
        records.append(record(f"emu_speed_streaming_cpu_{layout}", m["seconds"] / m["cpu_s"], "emulated s/CPU s",
                              "real time", 1.0, m["seconds"] / m["cpu_s"]))

        p = m["panel"]
        line = (f"{layout}: {m['frames_acked']} frames ACKed in {m['seconds'] * 1e3:.1f} emulated ms "
                f"({m['wall_s']:.1f} s wall, {m['cpu_s']:.1f} s CPU, {m['instructions'] / m['wall_s'] / 1e6:.1f} M "
                f"instructions/wall s); panel STATS over the run: crc {p['crc']}, framing {p['framing']}, "
                f"NAKs sent {p['naks_sent']}; NAKs the host got: {m['host_naks'] or 'none'}")
        print(json.dumps({"layout": layout, **m}) if args.json else line, file=sys.stderr if args.json else sys.stdout)
    emit(records, args.json)


if __name__ == "__main__":
    main()
