"""The pin trace: what the panel's drive pins did, in emulated time (picoseconds).

Producers are the peripheral models: GPIO output data changes (ODR through ODR or BSRR writes) for
pins in output mode, a timer's channel output for a pin in its alternate function, SPI1's clock
and data for its pins. Consumers (the board model) subscribe to what they need. Events come in
time order per producer; a consumer that merges several producers sorts by time where it matters.

    pin(port, pin, level, t_ps)           a pin's output level changed (port "A".."C", pin 0..15)
    shift(bits, t0_ps, ps_per_bit)        an SPI transfer of len(bits) bits (0/1, in the order they
                                          leave MOSI) clocked from t0_ps, one bit per ps_per_bit:
                                          bit k is sampled at the rising SCK edge of its bit time
"""
from __future__ import annotations


class Trace:
    def __init__(self) -> None:
        self._pin: list = []
        self._shift: list = []

    @property
    def subscribed(self) -> bool:
        """Someone listens (the machine skips making the events otherwise)."""
        return bool(self._pin or self._shift)

    def on_pin(self, callback) -> None:
        self._pin.append(callback)

    def on_shift(self, callback) -> None:
        self._shift.append(callback)

    def pin(self, port: str, pin: int, level: int, t_ps: int) -> None:
        for cb in self._pin:
            cb(port, pin, level, t_ps)

    def shift(self, bits: bytes, t0_ps: int, ps_per_bit: int) -> None:
        for cb in self._shift:
            cb(bits, t0_ps, ps_per_bit)
