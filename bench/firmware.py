"""Firmware figures: frame conversion cost, refresh rate at 8 bits, flash and RAM of the STM32F4 image.

- frame_conversion: x86-64 instructions of one lp_display_submit (LUT, demux, bit planes, power
  estimate) on the host build at -O2, counted by valgrind's callgrind (deterministic; not Cortex-M4
  instructions), against the cycles of one 60 fps frame period at 168 MHz. The ratio is the share
  if the M4 retired about one instruction per cycle (an assumption, not a measurement).
- refresh_8bit: the refresh rate the scan timing gives at 8-bit depth for each shipped layout
  (firmware/src/core/lp_scan.c's model with the layout's LSB and blanking and a 21 MHz SPI shift
  clock), against the 400 Hz goal.
- flash / ram: arm-none-eabi-size of `make firmware BOARD=stm32f4 LAYOUT=quad1024` (RAM with the
  4 KB stack reserve), against the 48 KB / 64 KB goals.
The references here are fixed goals or budgets, not same-run measurements: every figure is a
count (instructions, bytes, a timing model), which machine noise does not change.
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

from benchlib import emit, record

ROOT = Path(__file__).resolve().parent.parent
TESTS_BUILD = ROOT / "build" / "firmware-tests"
FRAME_CYCLES = 168_000_000 // 60
SIZE_LINE = re.compile(r"flash (\d+) B of .* RAM (\d+) B of")


def run(cmd: list[str], **kw) -> str:
    return subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT, **kw).stdout


def display_figures(iterations: int) -> list[dict]:
    run(["cmake", "-S", "firmware", "-B", str(TESTS_BUILD), f"-DPython3_EXECUTABLE={sys.executable}",
         "--log-level=WARNING"])
    run(["cmake", "--build", str(TESTS_BUILD), "--target", "bench_display_programs", "--parallel"])
    out = run([sys.executable, "firmware/tests/bench_display.py", str(TESTS_BUILD), "--iterations", str(iterations)])
    return json.loads(out)["layouts"]


def image_size(layout: str) -> tuple[int, int]:
    out = run(["make", "--no-print-directory", "firmware", "BOARD=stm32f4", f"LAYOUT=hw_layouts/{layout}.json"])
    m = SIZE_LINE.search(out)
    if not m:
        raise SystemExit(f"no size line in the firmware build output:\n{out}")
    return int(m.group(1)), int(m.group(2))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=20, help="conversions counted per layout")
    ap.add_argument("--layout", default="quad1024", help="layout of the flash/RAM figure")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    records = []
    for lay in display_figures(args.iterations):
        ins = lay.get("instructions_per_submit")
        if ins is None:
            raise SystemExit("valgrind is needed for the instruction counts (apt-get install valgrind)")
        records.append(record(f"frame_conversion {lay['layout']} cells={lay['cells']}", ins,
                              "x86-64 instructions",
                              "60 fps frame period at 168 MHz, cycles (goal: <= 10 %)", FRAME_CYCLES,
                              ins / FRAME_CYCLES))
    for lay in display_figures(1):
        hz = lay["refresh_hz_x100_8bit"] / 100
        records.append(record(f"refresh_8bit {lay['layout']}", hz, "Hz", "goal for quad1024", 400.0, hz / 400.0))
    flash, ram = image_size(args.layout)
    records.append(record(f"flash stm32f4-{args.layout}", flash, "B", "goal 48 KB", 48 * 1024, flash / (48 * 1024)))
    records.append(record(f"ram stm32f4-{args.layout}", ram, "B", "goal 64 KB", 64 * 1024, ram / (64 * 1024)))
    emit(records, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
