"""The emulated Cortex-M4 (latpanel.emu.machine) on a small program of its own (tests/emu/core_test.c,
built here with arm-none-eabi-gcc): exception entry and return as ARMv7-M B1.5 specifies them,
preemption by priority, PRIMASK holding an interrupt back until the CPSIE, SysTick's period, WFI
sleeping until an interrupt (with PRIMASK set too), and SYSRESETREQ restarting from the vector table with RAM kept. Expected values are the architecture's,
worked out by hand in each test."""
from __future__ import annotations

import shutil
import struct
import subprocess
from pathlib import Path

import pytest

pytest.importorskip("unicorn")

from latpanel.emu.core_peripherals import CorePeripherals  # noqa: E402
from latpanel.emu.machine import Machine  # noqa: E402
from unicorn.arm_const import UC_ARM_REG_IPSR  # noqa: E402

HERE = Path(__file__).resolve().parent / "emu"
FIELDS = ("magic systicks o0 o1 o2 o3 o4 o5 o6 o7 order_n nested_seen sp_restored r4_kept resets done "
          "wfi_woke_masked wfi_taken_at_cpsie wfi_wakes").split()
CYCLE_PS = 10 ** 12 // 16_000_000  # no RCC model here: the machine runs at HSI's 16 MHz


@pytest.fixture(scope="module")
def program(tmp_path_factory) -> bytes:
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc not installed")
    out = tmp_path_factory.mktemp("core_test")
    elf, binary = out / "core_test.elf", out / "core_test.bin"
    subprocess.run(["arm-none-eabi-gcc", "-mcpu=cortex-m4", "-mthumb", "-Os", "-std=c11", "-Wall", "-Wextra",
                    "-Werror", "-nostdlib", "-ffreestanding", "-T", str(HERE / "core_test.ld"),
                    str(HERE / "core_test.c"), "-o", str(elf)], check=True)
    subprocess.run(["arm-none-eabi-objcopy", "-O", "binary", str(elf), str(binary)], check=True)
    return binary.read_bytes()


def results(machine) -> dict:
    return dict(zip(FIELDS, struct.unpack(f"<{len(FIELDS)}I", machine.uc.mem_read(0x20000000, 4 * len(FIELDS)))))


def boot(program: bytes, monkeypatch=None, entries=None) -> Machine:
    m = Machine()
    m.attach_core(CorePeripherals(m))
    m.load_flash(0, program)
    if entries is not None:  # every exception entry: (its number, as IPSR then has it; the time)
        real = Machine.take_pending

        def take_pending(self):
            entered = real(self)
            if entered:
                entries.append((self.uc.reg_read(UC_ARM_REG_IPSR), self.now_ps))
            return entered

        monkeypatch.setattr(Machine, "take_pending", take_pending)
    m.reset()
    return m


def run_until_done(m: Machine, done: int, limit_ms: int = 50) -> dict:
    for _ in range(limit_ms * 10):
        m.run_slice(m.now_ps + 10 ** 8)  # 0.1 ms of emulated time a slice
        r = results(m)
        if r["done"] == done:
            return r
    raise AssertionError(f"the program did not reach done={done}: {results(m)}")


def test_the_block_counter_counts_thumb2_instructions_by_their_encodings(tmp_path, monkeypatch):
    """tests/emu/count.s: the first block (movs, subs, movw.w, bne: 4), nine more passes of the
    loop (subs, movw.w, bne: 27), then the block of the register read (mov.w, ldr, b .: 3, counted
    when the block starts): 34 instructions counted when the read happens. Cycles (Cortex-M4 TRM
    table 3-1, P = 2, no wait states without a FLASH model): the first block 1 + 1 + 1 + 1 (bne not
    yet known taken) = 4; each of the nine loop passes is reached by a taken bne, 2 + 1 + 1 + 1 = 5:
    45; the last block, reached by the bne not taken, mov.w 1 + ldr 2 + b 1 = 4: 53 cycles."""
    if shutil.which("arm-none-eabi-as") is None:
        pytest.skip("arm-none-eabi-as not installed")
    obj, binary = tmp_path / "count.o", tmp_path / "count.bin"
    subprocess.run(["arm-none-eabi-as", "-mcpu=cortex-m4", "-mthumb", str(HERE / "count.s"), "-o", str(obj)], check=True)
    subprocess.run(["arm-none-eabi-objcopy", "-O", "binary", str(obj), str(binary)], check=True)
    seen = []
    real = Machine._mmio_read

    def read(self, uc, offset, size, base):
        value = real(self, uc, offset, size, base)
        seen.append((self.instructions, self.now_ps))
        return value

    monkeypatch.setattr(Machine, "_mmio_read", read)  # before the machine maps its I/O to it
    m = Machine()
    m.attach_core(CorePeripherals(m))
    m.load_flash(0, binary.read_bytes())
    m.reset()
    m.run_slice(10 ** 9)
    assert seen[0] == (34, 53 * CYCLE_PS)


def test_preemption_order_primask_and_the_frame_are_as_armv7m_says(program):
    r = run_until_done(boot(program), done=1)
    # IRQ0 (priority 0xC0) pends IRQ1 (0x40): IRQ1 preempts it at once (10, 20, 11), then thread mode
    # goes on (1); with PRIMASK set the pended IRQ1 waits (2) and runs right after CPSIE (20, 3)
    assert [r[f"o{k}"] for k in range(r["order_n"])] == [10, 20, 11, 1, 2, 20, 3]
    assert r["nested_seen"] == 1
    assert r["sp_restored"] == 1 and r["r4_kept"] == 1  # the frame is unstacked exactly, callee-saved kept


def test_systick_interrupts_come_every_reload_plus_one_cycles(program, monkeypatch):
    entries: list = []
    m = boot(program, monkeypatch, entries)
    r = run_until_done(m, done=1)
    assert r["systicks"] == 5 + 6  # the count loop's 5, then the six WFIs' wakes
    ticks = [t for number, t in entries if number == 15]
    assert len(ticks) == 11
    period = 1000 * CYCLE_PS  # RVR = 999: RVR + 1 cycles (B3.3.1)
    for a, b in zip(ticks, ticks[1:]):
        # taken at the first block boundary after the count reaches 0: the polling loop is a few
        # instructions, the handler's entry and return a couple of dozen cycles
        assert period - 40 * CYCLE_PS <= b - a <= period + 40 * CYCLE_PS, (b - a) / CYCLE_PS


def test_wfi_sleeps_until_an_interrupt_wakes_it_even_with_primask_set(program):
    m = boot(program)
    r = run_until_done(m, done=1)
    # B1.5.19: the SysTick that comes while PRIMASK is set ends the WFI, its handler waits for CPSIE
    assert r["wfi_woke_masked"] == 1 and r["wfi_taken_at_cpsie"] == 1
    assert r["wfi_wakes"] == 6
    # asleep, no instruction runs and time jumps: each of the six WFIs sleeps from a few cycles
    # after a SysTick (the handler's return, the loop) to the next one, RVR + 1 = 1000 cycles apart
    assert 6 * 900 * CYCLE_PS <= m.sleep_ps <= 6 * 1000 * CYCLE_PS, m.sleep_ps / CYCLE_PS


def test_sysresetreq_restarts_from_the_vector_table_and_keeps_ram(program):
    m = boot(program)
    r = run_until_done(m, done=2)
    assert r["resets"] == 1 and r["magic"] == 0x5EC0DE
