"""Firmware figures, measured on the emulated STM32F4 (latpanel.emu) running the real binaries.

For each layout (default: every shipped one), `make firmware BOARD=stm32f4 LAYOUT=...` into
build/bench-firmware, then latpanel-full.bin on the emulated board from reset: HELLO, SET_SCAN to
8 bits (no dithering), then a stretch with no traffic and a stream of random RGB888 frames at the
link's rate. Cycles are the emulator's Cortex-M4 estimate (host/latpanel/emu/block_counter.c states
it: TRM Table 3-1 per instruction class, P = 2, FLASH_ACR's 5 wait states on a non-sequential
fetch the modelled 64-line ART cache misses); instructions are exact.

- conversion: one call of the firmware's `convert` (lut, demux, bit planes, power estimate) and of
  lp_display_submit (the frame copy and convert), inclusive, thread mode only (interrupts taken
  meanwhile are theirs), per call while the stream is received. Against the instructions of the same
  calls (the one-cycle-per-instruction figure) and against the goal, 10 % of a 60 fps period at
  168 MHz (280 000 cycles).
- scan: handler-mode cycles of the scan interrupts (SysTick = exception 15, TIM3 = 45, DMA2 stream 3
  = 75, whichever the drive in the tree uses) between two refresh boundaries of the pin board, per
  refresh; its CPU load (those cycles over the elapsed cycles at 168 MHz), against the 20 % goal.
- refresh: refreshes per emulated second at the pins, against the firmware's own timing model's
  prediction in the same run (firmware/src/core/lp_scan.c, STATS refresh_hz_x100) and the 400 Hz goal.
- link: the receive path's cycles per byte received while the stream arrives: lp_port_link_read
  (the copy out of the ring DMA2 fills, link.c), the decoder lp_device_rx (COBS, CRC, the frame
  buffers; without the lp_display_submit a PRESENT makes it call, counted under conversion), both
  inclusive in thread mode, and the USART1 interrupt (exception 53, which only
  QEMU's build takes: on the chip the DMA receives); against the instructions of the same code,
  and against the cycles between two bytes at the link's baud (the ratio is the CPU share at full
  link rate).
- flash / ram: the size line of the stm32f4 build, against the 48 KB / 64 KB goals.
With --zero-wait-states the flash has none whatever FLASH_ACR says: the difference is what they cost.
Every figure is a count in emulated time: the host's load does not change it. Progress on stderr.
"""
from __future__ import annotations

import argparse
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from benchlib import emit, record
from qemu_stream import firmware_baud

ROOT = Path(__file__).resolve().parent.parent
BUILD = ROOT / "build" / "bench-firmware"
SYSCLK_HZ = 168_000_000
FRAME_CYCLES = SYSCLK_HZ // 60
SIZE_LINE = re.compile(r"flash (\d+) B of .* RAM (\d+) B of")
MS = 1_000_000  # ns
SCAN_EXCEPTIONS = (15, 16 + 29, 16 + 59)  # SysTick, TIM3 (IRQ 29), DMA2 stream 3 (IRQ 59)
USART1_EXCEPTION = 16 + 37
DEPTH = 8
GOALS = {"refresh_hz": 400.0, "scan_load": 0.20, "conversion_share": 0.10}


def progress(msg: str) -> None:
    print(f"bench/firmware: {msg}", file=sys.stderr, flush=True)


def build(layout: Path) -> tuple[Path, int, int]:
    """(output folder, flash bytes, RAM bytes) of the stm32f4 build for the layout."""
    out = subprocess.run(["make", "--no-print-directory", "firmware", "BOARD=stm32f4", f"LAYOUT={layout}",
                          f"BUILD={BUILD}"], cwd=ROOT, check=True, capture_output=True, text=True).stdout
    m = SIZE_LINE.search(out)
    if not m:
        raise SystemExit(f"no size line in the firmware build output:\n{out}")
    return BUILD / "firmware" / f"stm32f4-{layout.stem}", int(m.group(1)), int(m.group(2))


class Host:
    """The host end of the emulated board's link, stepped in emulated time."""

    def __init__(self, panel) -> None:
        from latpanel.protocol import StreamDecoder

        self.panel = panel
        self.decoder = StreamDecoder(4096)
        self.seq = 0
        self.replies: list = []
        self.sent = 0

    def send(self, *messages) -> None:
        from latpanel.protocol import wire

        data = b"".join(wire(m, (self.seq + k) & 0xFFFF) for k, m in enumerate(messages))
        self.seq += len(messages)
        self.sent += len(data)
        self.panel.write(data)

    def run(self, ns: int) -> None:
        from latpanel.protocol import Packet, decode_packet

        self.panel.advance(ns)
        for event in self.decoder.feed(self.panel.read()):
            if isinstance(event, Packet):
                self.replies.append(decode_packet(event))

    def until(self, kind, ns_max: int, resend=None, step_ns: int = MS):
        for k in range(max(1, ns_max // step_ns)):
            if resend is not None and k % 20 == 0:
                self.send(resend)
            self.run(step_ns)
            found = [r for r in self.replies if isinstance(r, kind)]
            if found:
                self.replies.clear()
                return found[-1]
        raise SystemExit(f"no {kind.__name__} from the emulated board within {ns_max / MS:.0f} ms")


def measure(name: str, layout: Path, frames: int, scan_refreshes: int) -> tuple[list[dict], float]:
    from latpanel.emu.panel import EmulatedPanel
    from latpanel.emu.profile import CallTotals, Profiler, counts
    from latpanel.protocol.constants import PixelFormat
    from latpanel.protocol.frames import frame_packets
    from latpanel.protocol.messages import Ack, GetStats, Hello, Info, SetScan, Stats

    t_wall = time.perf_counter()
    progress(f"{name}: building")
    out, flash, ram = build(layout)
    panel = EmulatedPanel(layout, out / "latpanel-full.bin")
    m = panel.chip.machine
    prof = Profiler(m, out / "latpanel.elf")
    submit = prof.function("lp_display_submit")
    link_read, device_rx = prof.function("lp_port_link_read"), prof.function("lp_device_rx")
    try:
        convert = prof.function("convert")  # static: the compiler may inline it (then only submit is measured)
    except ValueError:
        convert = None
    # (end time, counts, spin-loop time skipped, exceptions taken) at each refresh boundary of the pin board
    marks: list = []
    panel.chip.pins.on_refresh(lambda _index, t_ps: marks.append((t_ps, counts(m), m.spin_skipped_ps,
                                                                   m.exceptions_taken)))
    host = Host(panel)
    progress(f"{name}: booting the emulated board")
    host.panel.write(b"\x00")
    info = host.until(Info, 300 * MS, resend=Hello(host_version=1))
    host.send(SetScan(bit_depth=DEPTH, dither=0, lsb_ns=0, blank_ns=0))
    host.until(Ack, 50 * MS)
    host.send(GetStats())
    stats = host.until(Stats, 50 * MS)
    model_hz = stats.refresh_hz_x100 / 100
    depth = stats.bit_depth

    # no traffic: the scan alone, from the second refresh after the new depth was taken
    start = len(marks) + 2
    while len(marks) < start + scan_refreshes + 1:
        host.run(MS)
        if panel.now_ns // MS % 5 == 0:
                progress(f"{name}: scan, {max(0, len(marks) - start)}/{scan_refreshes + 1} refresh boundaries, "
                     f"{panel.now_ns / 1e6:.1f} ms emulated")
    (t0, c0, s0, x0), (t1, c1, s1, x1) = marks[start], marks[start + scan_refreshes]
    dt_ps, spent, n = t1 - t0, c1 - c0, scan_refreshes
    scan_cycles = spent.cycles_in(*SCAN_EXCEPTIONS)
    scan_instr = spent.instructions_in(*SCAN_EXCEPTIONS)
    refresh_hz = n * 1e12 / dt_ps
    load = scan_cycles / (dt_ps * SYSCLK_HZ / 1e12)
    progress(f"{name}: per refresh, (instructions, cycles) by exception number: "
             + ", ".join(f"{x}: ({i // n}, {c // n})" for x, (i, c) in spent.active().items())
             + f"; {(x1 - x0) // n} exceptions taken; spin loops the emulator skipped (counted as cycles): "
             f"{(s1 - s0) * SYSCLK_HZ // n // 10**12} cycles")

    # a stream of frames at the link's rate
    rng = np.random.default_rng(1)
    messages = []
    for f in range(frames):
        cells = rng.integers(0, 256, size=(info.cells_per_module * info.module_count, 3), dtype=np.uint8)
        messages += frame_packets(f + 1, cells, PixelFormat.RGB888, info.max_payload)
    no_calls = CallTotals(0, 0, 0)
    before_counts, before_submit = counts(m), submit.totals()
    before_rx = (link_read.totals(), device_rx.totals())
    before_convert = convert.totals() if convert else no_calls
    host.send(*messages)
    offered = panel.chip.link_backlog()  # bytes on their way to USART1, paced at its baud rate
    while (submit.totals() - before_submit).calls < frames or panel.chip.link_backlog():
        host.run(MS)
        if panel.now_ns // MS % 5 == 0:
            progress(f"{name}: stream, {(submit.totals() - before_submit).calls}/{frames} frames converted, "
                     f"{panel.chip.link_backlog()} bytes not yet received, {panel.now_ns / 1e6:.1f} ms emulated")
        if panel.now_ns > 5_000 * MS:
            raise SystemExit(f"{name}: the stream did not finish in 5 s of emulated time")
    received = offered - panel.chip.link_backlog()
    streamed = counts(m) - before_counts
    conv = (convert.totals() if convert else no_calls) - before_convert
    sub = submit.totals() - before_submit
    read, decode = link_read.totals() - before_rx[0], device_rx.totals() - before_rx[1]
    # a PRESENT is handled inside lp_device_rx: its lp_display_submit (the conversion) is not the link's
    decode = CallTotals(decode.calls, decode.instructions - sub.instructions, decode.cycles - sub.cycles)
    rx_cycles = streamed.cycles_in(USART1_EXCEPTION) + read.cycles + decode.cycles
    rx_instr = streamed.instructions_in(USART1_EXCEPTION) + read.instructions + decode.instructions
    rx_irq_share = streamed.cycles_in(USART1_EXCEPTION) / max(1, rx_cycles)
    wall = time.perf_counter() - t_wall
    progress(f"{name}: done in {wall:.0f} s wall, {panel.now_ns / 1e6:.0f} ms emulated, "
             f"{m.instructions / 1e6:.1f} M instructions; {received} bytes received, "
             f"{panel.stats()['usart_rx_lost']} lost")

    tag = f"{name} {depth} bits"
    recs = []
    if conv.calls:
        per = conv.cycles / conv.calls
        recs.append(record(f"conversion {tag}: convert, cycles per frame", per, "cycles",
                           "instructions of the same calls (1 cycle each)", conv.instructions / conv.calls,
                           per / (conv.instructions / conv.calls)))
        recs.append(record(f"conversion {tag}: convert, share of a 60 fps period", 100 * per / FRAME_CYCLES, "%",
                           "goal, % of 168 MHz / 60", 100 * GOALS["conversion_share"],
                           per / FRAME_CYCLES / GOALS["conversion_share"]))
    if sub.calls:
        per = sub.cycles / sub.calls
        recs.append(record(f"conversion {tag}: lp_display_submit (copy + convert), cycles per frame", per,
                           "cycles", "instructions of the same calls", sub.instructions / sub.calls,
                           per / (sub.instructions / sub.calls)))
    recs.append(record(f"scan {tag}: scan interrupts, cycles per refresh", scan_cycles / n, "cycles",
                       "instructions of the same interrupts", scan_instr / n, scan_cycles / max(1, scan_instr)))
    recs.append(record(f"scan {tag}: CPU load of scanning", 100 * load, "%", "goal, at most %",
                       100 * GOALS["scan_load"], load / GOALS["scan_load"]))
    recs.append(record(f"refresh {tag}: at the pins, emulated time", refresh_hz, "Hz",
                       "firmware's timing model (STATS refresh_hz_x100)", model_hz,
                       refresh_hz / model_hz if model_hz else float("nan")))
    recs.append(record(f"refresh {tag}: at the pins, emulated time", refresh_hz, "Hz", "goal (quad1024)",
                       GOALS["refresh_hz"], refresh_hz / GOALS["refresh_hz"]))
    if received:
        per_byte = rx_cycles / received
        progress(f"{name}: receive path {per_byte:.1f} cycles per byte ({100 * rx_irq_share:.0f} % in the USART1 "
                 f"interrupt), ring read {read.cycles / received:.1f}, decoder {decode.cycles / received:.1f}")
        recs.append(record(f"link {name}: receive path (ring read + decoder + USART1 interrupt), cycles per byte",
                           per_byte, "cycles", "instructions per received byte", rx_instr / received,
                           per_byte / max(1e-9, rx_instr / received)))
        between = SYSCLK_HZ / (firmware_baud() / 10)  # 8N1: 10 bits a byte
        recs.append(record(f"link {name}: receive path, cycles per byte", per_byte, "cycles",
                           "cycles between two bytes at the link's baud (ratio: the CPU share at full rate)",
                           between, per_byte / between))
    recs.append(record(f"flash stm32f4-{name}", flash, "B", "goal 48 KB", 48 * 1024, flash / (48 * 1024)))
    recs.append(record(f"ram stm32f4-{name}", ram, "B", "goal 64 KB", 64 * 1024, ram / (64 * 1024)))
    return recs, wall


def main() -> int:
    from latpanel.layout.shipped import shipped

    layouts = shipped()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layouts", nargs="+", default=sorted(layouts), choices=sorted(layouts), metavar="NAME",
                    help=f"shipped layouts to measure (default: all: {' '.join(sorted(layouts))})")
    ap.add_argument("--frames", type=int, default=3, help="frames streamed per layout")
    ap.add_argument("--refreshes", type=int, default=3, help="refreshes measured with no traffic")
    ap.add_argument("--zero-wait-states", action="store_true",
                    help="run the flash at 0 wait states whatever FLASH_ACR says: what the wait states cost")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.zero_wait_states:
        from latpanel.emu.counter import ACR_LATENCY, BlockCounter

        timing = BlockCounter.flash_timing
        BlockCounter.flash_timing = lambda self, acr: timing(self, acr & ~ACR_LATENCY)
    records = []
    for name in args.layouts:
        recs, _ = measure(name, layouts[name], args.frames, args.refreshes)
        records += recs
    emit(records, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
