"""The pin-level board model (latpanel.emu.board.PinBoard) driven through a Trace by pin traces
built here from first principles: the chain bits of each row from the board description's target
table, shifted in the order lp_port.h gives (bit j of an n-bit shift ends at chain index n - 1 - j),
latched, the row's address on PC0..PC7, OE pulsed low for on-times proportional to the bit weights
of an N-bit code. The pins are drive.c's, written out here, not taken from the module. The same
operations also go to the C virtual board (simulator/virtual_board.c, compiled alone) as a second,
independent decoder."""
import ctypes
import re
from pathlib import Path

import numpy as np
import pytest

from latpanel.cbuild import shared_library
from latpanel.emu.board import WIRING, PinBoard
from latpanel.emu.trace import Trace
from latpanel.errors import RuntimeFailure
from latpanel.sim.board import board_from_layout

ROOT = Path(__file__).resolve().parent.parent
LAYOUTS = {name: str(ROOT / "hw_layouts" / f"{name}.json") for name in ("hex256", "quad1024")}

# firmware/ports/stm32f4/drive.c: PA5 SCK, PA7 MOSI, PB1 LAT (active high), PB0 OE (active low),
# PC0..PC7 address bits.
SCK, MOSI, LAT, OE = ("A", 5), ("A", 7), ("B", 1), ("B", 0)
ADDRESS_PINS = [("C", k) for k in range(8)]
PS = 1000          # the schedules below are in ns; the trace is in ps
NS_PER_BIT = 50    # shift clock of the schedules
LAT_HIGH_NS = 20


def chain_values(board, codes, row, plane, junk):
    """(row_bits,) the chain bits (index 0 nearest the data input) that show bit `plane` of each
    channel's code on `row`; chain positions that light nothing carry junk."""
    target = board.target.reshape(board.rows, board.row_bits)[row]
    bits = (codes[np.maximum(target, 0)] >> plane) & 1
    return np.where(target >= 0, bits, junk).astype(np.uint8)


class Schedule:
    """Drive operations in ns: ("address", t, a), ("shift", t, chain), ("latch", t),
    ("oe", t, on, period), in time order."""

    def __init__(self, board):
        self.board = board
        self.ops = []
        self.t = 0

    def visit_dark(self, address, ns):
        self.ops.append(("address", self.t, address))
        self.t += ns

    def row(self, r, codes, depth, lsb_ns, on_of_slot, blank_ns, latch_lead_ns, junk, address=None):
        """One row: address, plane 0 shifted and latched during the dark blank, then the planes'
        slots back to back (slot b = lsb_ns << b), plane b + 1 shifted while plane b is lit and
        latched latch_lead_ns before its slot starts."""
        b = self.board
        n_bits = b.row_bits + (-b.row_bits) % 8
        assert blank_ns > n_bits * NS_PER_BIT + LAT_HIGH_NS and lsb_ns > n_bits * NS_PER_BIT + latch_lead_ns + 1
        a = self.t
        self.ops.append(("address", a, int(b.row_address[r]) if address is None else address))
        self.ops.append(("shift", a, chain_values(b, codes, r, 0, junk)))
        self.ops.append(("oe", a, 0, blank_ns))  # the settling slot (no mark on the pin)
        self.ops.append(("latch", a + n_bits * NS_PER_BIT + 1))
        s = a + blank_ns
        for plane in range(depth):
            slot = lsb_ns << plane
            if plane:
                self.ops.append(("latch", s - latch_lead_ns))
            self.ops.append(("oe", s, on_of_slot(slot), slot))
            if plane + 1 < depth:
                self.ops.append(("shift", s + 1, chain_values(b, codes, r, plane + 1, junk)))
            s += slot
        self.t = s

    def refresh(self, codes, depth, lsb_ns, on_of_slot, blank_ns=12_000, latch_lead_ns=1, rows=None, seed=0):
        junk = np.random.default_rng(seed).integers(0, 2, self.board.row_bits)
        for r in range(self.board.rows) if rows is None else rows:
            self.row(r, codes, depth, lsb_ns, on_of_slot, blank_ns, latch_lead_ns, junk)


def play(ops, trace):
    """The operations as pin changes and transfers, through the trace, in time order."""
    events = []  # (t_ps, order, callable)
    level = {p: 0 for p in ADDRESS_PINS}

    def add(t_ps, fn, *args):
        events.append((t_ps, len(events), fn, args))

    for op in ops:
        kind, t = op[0], op[1] * PS
        if kind == "address":
            for k, pin in enumerate(ADDRESS_PINS):
                v = (op[2] >> k) & 1
                if v != level[pin]:
                    level[pin] = v
                    add(t, trace.pin, *pin, v, t)
        elif kind == "shift":
            chain = op[2]
            pad = (-len(chain)) % 8  # drive.c: whole bytes, the pad zeros go out first
            mosi = [0] * pad + [int(x) for x in chain[::-1]]
            add(t, trace.shift, bytes(mosi), t, NS_PER_BIT * PS)
        elif kind == "latch":
            add(t, trace.pin, *LAT, 1, t)
            add(t + LAT_HIGH_NS * PS, trace.pin, *LAT, 0, t + LAT_HIGH_NS * PS)
        elif kind == "oe":
            if op[2] > 0:
                add(t, trace.pin, *OE, 0, t)
                add(t + op[2] * PS, trace.pin, *OE, 1, t + op[2] * PS)
    events.sort(key=lambda e: (e[0], e[1]))
    for _, _, fn, args in events:
        fn(*args)
    return events[-1][0] if events else 0


def play_and_settle(ops, trace, board):
    """play, then settle after the last event: the pin changes of its last instant take effect."""
    board.settle(play(ops, trace) + PS)


def run(layout, ops):
    trace = Trace()
    board = PinBoard(layout, trace)
    play_and_settle(ops, trace, board)
    return board


def three_quarters(slot):
    return slot * 3 // 4


def random_codes(board, depth, seed):
    return np.random.default_rng(seed).integers(0, 1 << depth, board.cells * board.channels)


def test_wiring_is_drive_c():
    source = (ROOT / "firmware" / "ports" / "stm32f4" / "drive.c").read_text()
    assert re.search(r"#define PIN_OE (\d+)u\s+/\* PB(\d+) \*/", source).groups() == ("0", "0")
    assert re.search(r"#define PIN_LAT (\d+)u\s+/\* PB(\d+) \*/", source).groups() == ("1", "1")
    assert "#define ADDRESS_MASK 0xFFu /* PC0..PC7 */" in source
    assert "gpio_mode(GPIOA, 5, GPIO_AF, 5)" in source and "gpio_mode(GPIOA, 7, GPIO_AF, 5)" in source
    assert "CC3P: active low" in source
    assert (WIRING.sck, WIRING.mosi, WIRING.lat, WIRING.oe) == (SCK, MOSI, LAT, OE)
    assert (WIRING.lat_active, WIRING.oe_active) == (1, 0)
    assert list(WIRING.address) == ADDRESS_PINS


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_perceived_is_the_codes_weights(name):
    layout = LAYOUTS[name]
    board = board_from_layout(layout)
    depth, lsb = 8, 16_000
    first, last = random_codes(board, depth, 1), random_codes(board, depth, 2)
    s = Schedule(board)
    s.visit_dark(int(board.row_address[board.rows - 1]), 1_000)  # the scan was already running
    s.refresh(first, depth, lsb, three_quarters, seed=3)
    s.refresh(last, depth, lsb, three_quarters, seed=4)
    s.visit_dark(int(board.row_address[0]), 1_000)
    pins = run(layout, s.ops)
    # lit: sum of bit_b * (3/4)(lsb << b) = code * 3 lsb / 4; full scale: sum of the slots
    expected = (last * (3 * lsb // 4)) / (lsb * ((1 << depth) - 1))
    got = pins.perceived()
    assert got.shape == (board.cells, 3) and got.dtype == np.float64
    np.testing.assert_allclose(got.reshape(-1), expected, rtol=0, atol=1e-12)
    st = pins.stats()
    assert (st["refreshes"], st["incomplete_refreshes"], st["violations"], st["late_events"]) == (2, 0, 0, 0)
    assert st["pulses"] == 2 * board.rows * depth
    assert st["last_refresh_ps"] == board.rows * (12_000 + lsb * ((1 << depth) - 1)) * PS
    assert st["lit_ps"] == 2 * board.rows * three_quarters(lsb) * ((1 << depth) - 1) * PS


def test_perceived_uint8_reads_back_the_cie_input():
    """12-bit codes of the CIE 1931 lightness of each 8-bit value, at full duty (slots back to
    back, latched at the instant OE goes high): perceived_uint8 gives the values back."""
    layout = LAYOUTS["hex256"]
    board = board_from_layout(layout)
    values = np.random.default_rng(5).permutation(np.arange(board.cells * board.channels) % 256)
    lightness = 100.0 * values / 255.0
    y = np.where(lightness > 8.0, ((lightness + 16.0) / 116.0) ** 3, lightness * 27.0 / 24389.0)
    depth = 12
    codes = np.rint(y * ((1 << depth) - 1)).astype(np.int64)
    s = Schedule(board)
    s.visit_dark(int(board.row_address[board.rows - 1]), 1_000)
    s.refresh(codes, depth, 10_000, lambda slot: slot, latch_lead_ns=0)
    s.visit_dark(int(board.row_address[0]), 1_000)
    pins = run(layout, s.ops)
    st = pins.stats()
    assert (st["refreshes"], st["violations"]) == (1, 0)
    np.testing.assert_allclose(pins.perceived().reshape(-1), codes / ((1 << depth) - 1), rtol=0, atol=1e-12)
    out = pins.perceived_uint8()
    assert out.dtype == np.uint8 and out.shape == (board.cells, 3)
    np.testing.assert_array_equal(out.reshape(-1), values)


def test_refresh_counting():
    layout = LAYOUTS["hex256"]
    board = board_from_layout(layout)
    depth, lsb = 4, 4_000
    a, b = random_codes(board, depth, 6), random_codes(board, depth, 7)
    s = Schedule(board)  # from power-on: the address pins are low, row 0's address already
    for _ in range(3):
        s.refresh(a, depth, lsb, three_quarters)
    s.refresh(b, depth, lsb, three_quarters, rows=[r for r in range(board.rows) if r != 5])  # row 5 skipped
    s.visit_dark(int(board.row_address[0]), 1_000)
    ends = []
    trace = Trace()
    pins = PinBoard(layout, trace)
    pins.on_refresh(lambda index, t: ends.append((index, t)))
    play_and_settle(s.ops, trace, pins)
    st = pins.stats()
    # the first visit to row 0 changed no pin: refreshes 2 and 3 are complete, the 4th misses row 5
    assert (st["refreshes"], st["incomplete_refreshes"]) == (2, 1)
    assert st["violations"] == 0  # 7 -> 8 passes 0 pin by pin at one instant: no address of its own
    row_ns = 12_000 + lsb * ((1 << depth) - 1)
    assert ends == [(1, 2 * board.rows * row_ns * PS), (2, 3 * board.rows * row_ns * PS)]
    np.testing.assert_allclose(pins.perceived().reshape(-1), a * (3 * lsb // 4) / (lsb * 15), rtol=0, atol=1e-12)


def test_nothing_lit_while_oe_high():
    layout = LAYOUTS["hex256"]
    board = board_from_layout(layout)
    full = np.full(board.cells * board.channels, 15)
    for on_of_slot, lit in ((lambda slot: 0, False), (three_quarters, True)):
        s = Schedule(board)
        s.visit_dark(int(board.row_address[board.rows - 1]), 1_000)
        s.refresh(full, 4, 4_000, on_of_slot)
        s.visit_dark(int(board.row_address[0]), 1_000)
        pins = run(layout, s.ops)
        st = pins.stats()
        assert (st["refreshes"], st["violations"]) == (1, 0)
        assert pins.latched.all()  # every driver holds a 1 ...
        if lit:
            assert st["pulses"] > 0 and (pins.perceived() == 0.75).all()
        else:  # ... but OE never went low
            assert (st["pulses"], st["lit_ps"]) == (0, 0) and not pins.perceived().any()


def test_violations():
    layout = LAYOUTS["hex256"]
    trace = Trace()
    pins = PinBoard(layout, trace)
    trace.pin(*OE, 0, 1_000)
    trace.pin(*LAT, 1, 2_000)           # a latch while lit
    trace.pin(*LAT, 0, 3_000)
    trace.pin(*ADDRESS_PINS[0], 1, 4_000)  # an address change while lit
    trace.pin(*OE, 1, 5_000)
    assert (pins.stats()["latch_while_lit"], pins.stats()["address_while_lit"]) == (1, 1)
    trace.pin(*LAT, 1, 6_000)           # dark: fine
    trace.pin(*LAT, 0, 7_000)
    trace.pin(*ADDRESS_PINS[0], 0, 8_000)
    trace.pin(*ADDRESS_PINS[4], 1, 8_000)  # address 16: hex256 has addresses 0..15
    pins.settle(9_000)
    st = pins.stats()
    assert len(board_from_layout(layout).row_of_address) == 16
    assert (st["latch_while_lit"], st["address_while_lit"], st["unknown_address"], st["violations"]) == (1, 1, 1, 3)
    assert st["latches"] == 2 and st["pulses"] == 1


def test_address_change_while_lit_at_one_instant_with_oe():
    """OE going low at the instant the address changes: lit in the new row from that instant."""
    layout = LAYOUTS["hex256"]
    trace = Trace()
    pins = PinBoard(layout, trace)
    trace.pin(*ADDRESS_PINS[0], 1, 1_000)
    trace.pin(*OE, 0, 1_000)
    pins.settle(2_000)
    assert pins.stats()["address_while_lit"] == 1
    trace.pin(*OE, 1, 3_000)
    trace.pin(*ADDRESS_PINS[0], 0, 3_000)  # dark again at this instant: fine
    pins.settle(4_000)
    assert pins.stats()["violations"] == 1


def shift_and_latch(trace, mosi, t0, per_bit=NS_PER_BIT * PS, latch_at=None):
    trace.shift(bytes(mosi), t0, per_bit)
    t = latch_at if latch_at is not None else t0 + len(mosi) * per_bit
    trace.pin(*LAT, 1, t)
    trace.pin(*LAT, 0, t + LAT_HIGH_NS * PS)
    return t + LAT_HIGH_NS * PS


def test_chain_shift_order_and_timing():
    layout = LAYOUTS["hex256"]
    n = board_from_layout(layout).row_bits
    rng = np.random.default_rng(8)
    mosi = [int(x) for x in rng.integers(0, 2, n)]
    trace = Trace()
    pins = PinBoard(layout, trace)
    t = shift_and_latch(trace, mosi, 0)
    # lp_port.h: the bit shifted j-th ends at chain index n - 1 - j
    assert [int(pins.latched[n - 1 - j]) for j in range(n)] == mosi
    # two transfers push along like one
    t = shift_and_latch(trace, mosi[: n // 3], t + PS)
    t = shift_and_latch(trace, mosi[n // 3:], t + PS)
    assert [int(pins.latched[n - 1 - j]) for j in range(n)] == mosi
    # a longer transfer: the first bits fall off the far end
    t = shift_and_latch(trace, [1] * 5 + mosi, t + PS)
    assert [int(pins.latched[n - 1 - j]) for j in range(n)] == mosi
    # a latch inside a transfer takes the bits clocked so far (edges at t0 + k * per_bit)
    t = shift_and_latch(trace, [1] * n, t + PS)
    t0, per_bit = t + PS, NS_PER_BIT * PS
    shift_and_latch(trace, [0] * n, t0, latch_at=t0 + 9 * per_bit)  # edges 0..9: 10 zeros in
    assert list(pins.latched) == [0] * 10 + [1] * (n - 10)


def test_bit_banged_chain_equals_spi():
    """MOSI sampled at SCK's rising edges (GPIO) gives the same chain as an SPI transfer."""
    layout = LAYOUTS["hex256"]
    n = board_from_layout(layout).row_bits
    mosi = [int(x) for x in np.random.default_rng(9).integers(0, 2, n)]
    trace = Trace()
    pins = PinBoard(layout, trace)
    t = 0
    for bit in mosi:
        trace.pin(*MOSI, bit, t)
        trace.pin(*SCK, 1, t + 10 * PS)
        trace.pin(*SCK, 0, t + 30 * PS)
        t += 50 * PS
    trace.pin(*LAT, 1, t)
    assert [int(pins.latched[n - 1 - j]) for j in range(n)] == mosi


# --- the C virtual board, the same operations as its sink calls


class _Sink(ctypes.Structure):
    _fields_ = [
        ("ctx", ctypes.c_void_p),
        ("address", ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_uint64, ctypes.c_uint32)),
        ("shift", ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_uint64, ctypes.POINTER(ctypes.c_uint8), ctypes.c_size_t)),
        ("latch", ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_uint64)),
        ("oe", ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_uint64, ctypes.c_uint32, ctypes.c_uint32)),
    ]


_u32, _u64, _i32p = ctypes.c_uint32, ctypes.c_uint64, ctypes.POINTER(ctypes.c_int32)


class _VirtualBoard(ctypes.Structure):
    """simulator/virtual_board.h's struct virtual_board, field for field."""
    _fields_ = [
        ("rows", _u32), ("row_bits", _u32), ("cells", _u32), ("channels", _u32), ("address_count", _u32),
        ("row_of_address", _i32p), ("target", _i32p),
        ("shift_reg", ctypes.c_void_p), ("latched", ctypes.c_void_p), ("row", ctypes.c_int32),
        ("first_pulse", ctypes.c_bool), ("lit_from", _u64), ("lit_until", _u64), ("slot_end", _u64),
        ("lit_ns", ctypes.c_void_p), ("full_ns", ctypes.c_void_p), ("seen", ctypes.c_void_p),
        ("seen_count", _u32), ("in_refresh", ctypes.c_bool), ("refresh_start_ns", _u64),
        ("perceived", ctypes.POINTER(ctypes.c_double)), ("refreshes", _u64), ("incomplete", _u64),
        ("last_refresh_ns", _u64), ("violations", _u32), ("pulses", _u64),
        ("ev_completed", ctypes.c_bool), ("ev_started", ctypes.c_bool),
    ]


@pytest.fixture(scope="module")
def vb_lib():
    """virtual_board.c alone (it needs nothing of the firmware), so the cross-check does not
    wait for a whole simulator library build."""
    try:
        path = shared_library("vboard", [ROOT / "simulator" / "virtual_board.c"],
                              [ROOT / "simulator", ROOT / "firmware" / "ports" / "host"], {},
                              what="the virtual board", strict=True)
    except RuntimeFailure as exc:
        pytest.skip(f"no C virtual board: {exc}")
    lib = ctypes.CDLL(str(path))
    lib.vb_init.restype = ctypes.c_int
    lib.vb_init.argtypes = [ctypes.POINTER(_VirtualBoard)] + [_u32] * 5 + [_i32p, _i32p]
    lib.vb_sink.argtypes = [ctypes.POINTER(_VirtualBoard), ctypes.POINTER(_Sink)]
    lib.vb_free.argtypes = [ctypes.POINTER(_VirtualBoard)]
    return lib


def run_c(lib, board, ops):
    """(perceived (cells, 3), refreshes, incomplete, violations, pulses, last refresh ns)."""
    vb = _VirtualBoard()
    roa = np.ascontiguousarray(board.row_of_address, dtype=np.int32)
    target = board.target
    assert lib.vb_init(ctypes.byref(vb), board.rows, board.row_bits, board.cells, board.channels, len(roa),
                       roa.ctypes.data_as(_i32p), target.ctypes.data_as(_i32p)) == 0
    try:
        assert (vb.rows, vb.row_bits, vb.cells, vb.address_count) == (board.rows, board.row_bits, board.cells, len(roa))
        sink = _Sink()
        lib.vb_sink(ctypes.byref(vb), ctypes.byref(sink))
        for op in ops:
            kind, t = op[0], op[1]
            if kind == "address":
                sink.address(sink.ctx, t, op[2])
            elif kind == "shift":
                mosi = op[2][::-1]  # bit j of the shift lands at chain index n - 1 - j
                packed = np.packbits(mosi, bitorder="little")
                sink.shift(sink.ctx, t, packed.ctypes.data_as(ctypes.POINTER(ctypes.c_uint8)), len(mosi))
            elif kind == "latch":
                sink.latch(sink.ctx, t)
            else:
                sink.oe(sink.ctx, t, op[2], op[3])
        values = np.ctypeslib.as_array(vb.perceived, shape=(board.cells * board.channels,)).copy()
        return values.reshape(board.cells, board.channels), vb.refreshes, vb.incomplete, vb.violations, vb.pulses, vb.last_refresh_ns
    finally:
        lib.vb_free(ctypes.byref(vb))


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_matches_the_c_virtual_board(vb_lib, name):
    layout = LAYOUTS[name]
    board = board_from_layout(layout)
    depth, lsb = 6, 12_000
    s = Schedule(board)
    s.visit_dark(int(board.row_address[board.rows - 1]), 1_000)
    for k in range(3):
        s.refresh(random_codes(board, depth, 10 + k), depth, lsb, three_quarters, seed=k)
    s.visit_dark(int(board.row_address[0]), 1_000)
    c_light, refreshes, incomplete, violations, c_pulses, last_ns = run_c(vb_lib, board, s.ops)
    pins = run(layout, s.ops)
    st = pins.stats()
    assert c_light.any() and refreshes == 3
    np.testing.assert_array_equal(pins.perceived(), c_light)
    assert (st["refreshes"], st["incomplete_refreshes"], st["violations"]) == (refreshes, incomplete, violations)
    assert st["last_refresh_ps"] == last_ns * PS
    blanks = 3 * board.rows  # C counts the dark settling slots, which leave no mark on the pin
    assert st["pulses"] == c_pulses - blanks


def test_latch_inside_a_pulse_matches_the_c_virtual_board(vb_lib):
    """A latch inside the on-time (a rule break): both count it, and both light the new bits from
    that instant on."""
    layout = LAYOUTS["hex256"]
    board = board_from_layout(layout)
    depth, lsb = 4, 8_000
    s = Schedule(board)
    s.visit_dark(int(board.row_address[board.rows - 1]), 1_000)
    s.refresh(random_codes(board, depth, 20), depth, lsb, three_quarters, latch_lead_ns=1)
    # plane 3 of row 2 latched inside plane 2's pulse (lit from s_2 for 3/4 of 4 lsb = 24 us)
    blank, row_ns = 12_000, 12_000 + lsb * ((1 << depth) - 1)
    s_2 = 1_000 + 2 * row_ns + blank + lsb * 3
    s_3 = s_2 + lsb * 4
    index = s.ops.index(("latch", s_3 - 1))
    s.ops[index] = ("latch", s_2 + 5_000)
    s.ops.sort(key=lambda op: op[1])
    s.visit_dark(int(board.row_address[0]), 1_000)
    c_light, refreshes, _, violations, _, _ = run_c(vb_lib, board, s.ops)
    pins = run(layout, s.ops)
    assert (refreshes, violations) == (1, 1)
    assert (pins.stats()["refreshes"], pins.stats()["latch_while_lit"], pins.stats()["violations"]) == (1, 1, 1)
    np.testing.assert_array_equal(pins.perceived(), c_light)
