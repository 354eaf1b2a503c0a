"""The C peripheral models (latpanel/emu/native_*.c) against register traffic no firmware would
make: random offsets, sizes, values and times on every model of the chip, DMA streams pointed
anywhere, the clocks changed underneath. What may happen is what the chip's models promise: a
value, or a Fault naming a configuration no model covers (after which the machine stops). What must
not happen is a crash of the process (a bad pointer, a division by zero, an endless loop): the
models read addresses and counts from registers the firmware writes."""
from __future__ import annotations

import random

import pytest

from latpanel.emu.machine import Fault
from latpanel.emu.stm32f4 import Dma2, Gpio, Iwdg, Spi1, Tim2, Tim3, Usart1
from test_emu_peripherals import US, board, firmware_clock

SIZES = (1, 2, 4)


def chip(seed: int):
    m, rcc = board()
    if seed % 2:
        firmware_clock(m, rcc)
    gpio = {p: m.add(Gpio(m, p)) for p in "ABC"}
    usart = m.add(Usart1(m, tx_sink=lambda byte, t: None))
    spi = m.add(Spi1(m))
    models = [*gpio.values(), m.add(Tim2(m)), m.add(Tim3(m, outputs={3: (gpio["B"], 0, 2)})), spi,
              m.add(Dma2(m, spi, usart)), m.add(Iwdg(m, rcc)), usart]
    return m, rcc, models


@pytest.mark.parametrize("seed", range(6))
def test_random_register_traffic_never_crashes_a_c_model(seed):
    rng = random.Random(seed)
    m, rcc, models = chip(seed)
    faults = 0
    for _ in range(1500):
        model = rng.choice(models)
        offset = rng.randrange(0, 0x60) if rng.random() < 0.9 else rng.randrange(0, 0x400)
        size = rng.choice(SIZES)
        offset -= offset % size
        word = rng.choice((0, 1, 0xFFFF_FFFF, rng.getrandbits(32), rng.getrandbits(8) << 25 | 1,
                           0x2000_0000 + rng.randrange(0x2_0000), 0x0800_0000 + rng.randrange(0x10_0000),
                           0x1000_0000, 0x4001_300C, 0x4001_1004, rng.randrange(0x1_0000)))
        at = m.now_ps + rng.choice((0, 1, rng.randrange(1, 2 * US), rng.randrange(1, 20 * US)))
        try:
            if rng.random() < 0.5:
                m.wr(model, offset, word & ((1 << (8 * size)) - 1), size=size, at=at)
            else:
                m.rd(model, offset, size=size, at=at)
            if rng.random() < 0.02:
                model.reset()
            if rng.random() < 0.02:
                models[-1].offer(bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 300))))
        except Fault:
            faults += 1  # an unmodelled configuration: the model says so and changes nothing more
            m, rcc, models = chip(seed + 100 * faults)
    assert faults < 1500  # the traffic reached the models (not every access was refused)
