"""The emulated CPU's speed on code that only computes: instructions per second of wall time that
latpanel.emu's machine runs (Unicorn with the machine's C block counter and its run slices), next to
bare Unicorn running the same instructions in the same run (its `count` stop, which Unicorn does by
an instruction hook of its own). Issue 13's goal is 20 M instructions per second on this machine.

The program is bench/emu_loop.s (assembled with arm-none-eabi-as): a loop of a load, three
data-processing instructions, a store and a branch, run for 2 emulated seconds at the reset clock
(HSI, 16 MHz). What streaming costs on top (the peripherals, the interrupts, the link) is
bench/emu_stream.py's figure."""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchlib import emit, record

HERE = Path(__file__).resolve().parent


def program(work: Path) -> bytes:
    for tool in ("arm-none-eabi-as", "arm-none-eabi-ld", "arm-none-eabi-objcopy"):
        if shutil.which(tool) is None:
            sys.exit(f"emu_engine: {tool} is not installed (Debian: gcc-arm-none-eabi, binutils-arm-none-eabi)")
    obj, elf, out = work / "loop.o", work / "loop.elf", work / "loop.bin"
    subprocess.run(["arm-none-eabi-as", "-mcpu=cortex-m4", "-mthumb", str(HERE / "emu_loop.s"), "-o", str(obj)], check=True)
    subprocess.run(["arm-none-eabi-ld", "-Ttext=0", "-e", "0", str(obj), "-o", str(elf)], check=True)
    subprocess.run(["arm-none-eabi-objcopy", "-O", "binary", str(elf), str(out)], check=True)
    return out.read_bytes()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ms", type=int, default=2000, help="emulated milliseconds (default 2000)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from unicorn import UC_ARCH_ARM, UC_MODE_MCLASS, UC_MODE_THUMB, UC_PROT_ALL, Uc
    from unicorn.arm_const import UC_CPU_ARM_CORTEX_M4

    from latpanel.emu.core_peripherals import CorePeripherals
    from latpanel.emu.machine import Machine

    with tempfile.TemporaryDirectory(prefix="emu_engine-") as temp:
        code = program(Path(temp))
    m = Machine()
    m.attach_core(CorePeripherals(m))
    m.load_flash(0, code)
    m.reset()
    t0, i0 = time.perf_counter(), m.instructions
    m.run_until(args.ms * 10 ** 9)
    machine_s, n = time.perf_counter() - t0, m.instructions - i0
    u = Uc(UC_ARCH_ARM, UC_MODE_THUMB | UC_MODE_MCLASS)
    u.ctl_set_cpu_model(UC_CPU_ARM_CORTEX_M4)
    u.mem_map(0, 0x10000, UC_PROT_ALL)
    u.mem_map(0x2000_0000, 0x10000, UC_PROT_ALL)
    u.mem_write(0, code)
    entry = int.from_bytes(code[4:8], "little")
    t0 = time.perf_counter()
    u.emu_start(entry, 0xFFFF_FFFF, count=n)
    bare_s = time.perf_counter() - t0
    mips, bare = n / machine_s / 1e6, n / bare_s / 1e6
    if not args.json:
        print(f"{n} instructions: the machine in {machine_s:.3f} s, bare Unicorn in {bare_s:.3f} s")
    emit([record("emu_instructions_compute", mips, "M instructions/wall s", "bare Unicorn, same instructions",
                 bare, mips / bare)], args.json)


if __name__ == "__main__":
    main()
