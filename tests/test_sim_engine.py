"""The simulator engine: the real firmware core on the host port with the virtual board,
as build/sim/NAME/liblpsim.so driven through ctypes (latpanel.sim.engine.SimPanel)."""
import json
import os
from pathlib import Path

import numpy as np
import pytest

from latpanel.layout import load_layout
from latpanel.layout.geometry import centres
from latpanel.protocol import Pattern, PixelFormat, StreamDecoder, decode_packet, wire
from latpanel.protocol.frames import frame_packets
from latpanel.protocol.messages import Ack, Hello, Nak, Present, SetBrightness, TestPattern
from latpanel.sim.board import board_from_layout
from latpanel.sim.engine import CIE_LEVELS, SimPanel, inverse_cie

ROOT = Path(__file__).resolve().parent.parent
QUAD = str(ROOT / "hw_layouts" / "quad1024.json")
HEX = str(ROOT / "hw_layouts" / "hex256.json")
MS = 1_000_000


class Host:
    """The host side of a SimPanel's link: numbered messages out, decoded replies in."""

    def __init__(self, panel: SimPanel):
        self.p = panel
        self.seq = 1
        self.decoder = StreamDecoder(1024)
        self.replies = []
        panel.write(b"\x00")

    def send(self, *msgs):
        for m in msgs:
            self.p.write(wire(m, self.seq))
            self.seq += 1

    def pump(self, ns: int):
        self.p.advance(ns)
        for e in self.decoder.feed(self.p.read()):
            if hasattr(e, "type"):
                self.replies.append(decode_packet(e))

    def hello(self):
        self.send(Hello(1))
        self.pump(MS)
        return self.replies[-1]

    def frame(self, frame_id: int, cells: np.ndarray) -> Ack:
        packets = frame_packets(frame_id, cells, PixelFormat.RGB888, 1024)
        self.send(*packets)
        for _ in range(200):
            self.pump(MS)
            for r in self.replies:
                assert not isinstance(r, Nak), r
                if isinstance(r, Ack) and r.acked_type == Present.TYPE and r.frame_id == frame_id:
                    return r
        raise AssertionError("no ACK for PRESENT")

    def until_shown(self, frame_id: int, max_ms: int = 50):
        """Advances until a complete refresh showed frame_id; returns its perceived picture."""
        seen = []
        remove = self.p.on_refresh(lambda i, f: seen.append(self.p.perceived()) if f == frame_id and not seen else None)
        for _ in range(max_ms):
            self.pump(MS)
            if seen:
                remove()
                return seen[0]
        raise AssertionError(f"frame {frame_id} not shown within {max_ms} ms")


def cie_float(v):
    """CIE 1931 lightness (L* = 100 v / 255) as relative light, in floats: independent of the
    integer tables of the firmware and the engine."""
    lstar = 100.0 * np.asarray(v, dtype=np.float64) / 255.0
    return np.where(lstar > 8.0, ((lstar + 16.0) / 116.0) ** 3, lstar * 27.0 / 24389.0)


def readback_tolerance(depth: int) -> np.ndarray:
    """For each sent value v, how far its read-back value may be: the displayed code quantises the
    light to steps of q = 1 / (2^depth - 1) (whatever the rounding, the error is under one step),
    and the read-back is the value u whose light is nearest, so |Y(u) - Y(v)| <= 2q:
    tol(v) = max |u - v| over those u."""
    y = cie_float(np.arange(256))
    q = 1.0 / ((1 << depth) - 1)
    close = np.abs(y[:, None] - y[None, :]) <= 2 * q + 1e-6
    dist = np.abs(np.arange(256)[:, None] - np.arange(256)[None, :])
    return np.where(close, dist, 0).max(axis=1)


@pytest.fixture(scope="module")
def quad():
    p = SimPanel(QUAD)
    yield p
    p.close()


def test_engine_tables_match_the_cie_formula():
    assert np.abs(CIE_LEVELS / 65535.0 - cie_float(np.arange(256))).max() < 1 / 65535
    assert (inverse_cie(CIE_LEVELS / 65535.0) == np.arange(256)).all()


def test_board_description_follows_the_layout():
    b = board_from_layout(QUAD)
    layout = load_layout(QUAD)
    assert (b.rows, b.row_bits, b.cells) == (16, 4 * 48, 1024)
    # every channel of every cell is driven exactly once
    t = b.target
    assert sorted(t[t >= 0].tolist()) == list(range(1024 * 3))
    # module 1's chain follows module 0's; position pos, slot s at pos * 3 + s
    line, pos = layout.demux[5]
    assert b.cell[line, 48 + pos * 3 + 1] == 256 + 5 and b.channel[line, 48 + pos * 3 + 1] == 1


def test_frame_is_acked_and_perceived_as_sent(quad):
    host = Host(quad)
    info = host.hello()
    assert info.layout_id == quad.layout_id and info.cells_per_module * info.module_count == 1024
    cells = np.random.default_rng(5).integers(0, 256, size=(1024, 3), dtype=np.uint8)
    ack = host.frame(11, cells)
    assert ack.frame_id == 11
    light = host.until_shown(11)
    s = quad.stats()
    depth = s["bit_depth"]
    assert depth == 8 and s["violations"] == 0 and s["shown_frame_id"] == 11 and s["frames_shown"] >= 1
    assert s["crc_failures_seen"] == 0 and s["refresh_hz"] > 400
    assert ((light >= 0) & (light <= 1)).all()
    # Linear on-time: the light is exactly the displayed code over the top code.
    codes = CIE_LEVELS[cells] >> (16 - depth)
    assert np.abs(light - codes / ((1 << depth) - 1)).max() < 1e-12
    back = quad.perceived_uint8()
    assert back.dtype == np.uint8 and back.shape == (1024, 3)
    tol = readback_tolerance(depth)
    err = np.abs(back.astype(int) - cells.astype(int))
    assert (err <= tol[cells]).all(), f"worst {err.max()} at {np.unravel_index(err.argmax(), err.shape)}"
    # The bound is tight where the table is steep (tol 0 ... 2 above 128) and loose in the toe,
    # where 8 bits cannot tell the first values apart (inputs 0 ... 8 all show code 0).
    assert tol[160:].max() <= 1 and tol[255] == 0


def test_brightness_128_halves_the_light(quad):
    host = Host(quad)
    host.hello()
    cells = np.random.default_rng(9).integers(64, 256, size=(1024, 3), dtype=np.uint8)
    host.frame(21, cells)
    full = host.until_shown(21)
    host.send(SetBrightness(128))
    host.pump(5 * MS)
    half = quad.perceived()
    ratio = half / full
    # Brightness is the on-time's share of each slot: duty = round(128 / 255 * 2^16) / 2^16, each
    # pulse's on-time rounded down to whole ns, at most 1 ns per slot of >= lsb_ns (200 ns).
    duty = (128 * 65536 + 127) // 255 / 65536
    assert (ratio <= duty + 1e-12).all() and (ratio >= duty - 1 / 200).all()
    assert abs(ratio.mean() - 0.5) < 0.005
    host.send(SetBrightness(255))
    host.pump(5 * MS)
    assert quad.stats()["violations"] == 0


def test_walking_cell_lights_one_cell_at_a_time(quad):
    host = Host(quad)
    host.hello()
    layout = load_layout(QUAD)
    centre = centres(layout)
    start, period_ms, steps = 1000, 4, 6
    lit = []

    def record(index, frame_id):
        light = quad.perceived()
        on = np.flatnonzero(light.max(axis=1) > 0)
        lit.append((frame_id, on.tolist()))

    host.send(TestPattern(Pattern.WALK, 255, 255, 255, period_ms, start))
    remove = quad.on_refresh(record)
    host.pump(period_ms * steps * MS)
    remove()
    shown = [cells for frame_id, cells in lit if frame_id == 0xFFFF]
    assert len(shown) > steps * 2
    assert all(len(c) == 1 for c in shown), [c for c in shown if len(c) != 1][:3]
    order = [c[0] for c in shown]
    visited = [c for k, c in enumerate(order) if k == 0 or c != order[k - 1]]
    expected = [(start + k) % 1024 for k in range(len(visited))]
    assert len(visited) >= steps - 1
    assert [centre[c] for c in visited] == [centre[c] for c in expected]
    assert visited[0] == start and visited == expected, visited
    assert quad.stats()["violations"] == 0
    host.send(TestPattern(Pattern.OFF, 0, 0, 0, 0, 0))
    host.pump(5 * MS)


def _swapped_copy(src: str, dst: Path, i: int, j: int) -> None:
    doc = json.loads(Path(src).read_text())
    table = [list(e) for e in load_layout(src).demux]
    table[i], table[j] = table[j], table[i]
    doc["demux_map"] = {"table": table}
    dst.write_text(json.dumps(doc))


@pytest.mark.parametrize("path", [HEX, QUAD], ids=["hex256", "quad1024"])
def test_swapped_demux_map_is_detected(path, tmp_path):
    i, j = 3, 200
    swapped = tmp_path / "swapped.json"
    _swapped_copy(path, swapped, i, j)
    n = load_layout(path).cells
    total = load_layout(path).cells_total
    cells = np.random.default_rng(1).integers(0, 256, size=(total, 3), dtype=np.uint8)
    pictures = []
    for board in (None, str(swapped)):
        with SimPanel(path, board) as p:
            host = Host(p)
            host.hello()
            host.frame(5, cells)
            pictures.append(host.until_shown(5))
            assert p.stats()["violations"] == 0
    good, bad = pictures
    differ = set(np.flatnonzero(np.abs(good - bad).max(axis=1) > 0).tolist())
    # The map is per module: the two lattice indices of every module.
    modules = total // n
    assert differ == {k * n + c for k in range(modules) for c in (i, j)}
    for k in range(modules):
        assert np.array_equal(bad[k * n + i], good[k * n + j]) and np.array_equal(bad[k * n + j], good[k * n + i])


def test_two_panels_of_one_layout_are_independent():
    with SimPanel(HEX) as a, SimPanel(HEX) as b:
        ha, hb = Host(a), Host(b)
        ha.hello()
        hb.hello()
        white = np.full((256, 3), 255, np.uint8)
        ha.frame(1, white)
        pa = ha.until_shown(1)
        hb.pump(5 * MS)
        assert pa.min() == 1.0 and b.perceived().max() == 0.0


def test_a_board_that_does_not_fit_the_firmware_is_refused():
    with pytest.raises(ValueError, match="does not fit"):
        SimPanel(QUAD, HEX)


def test_select_addressing_and_colour_order(tmp_path):
    """A layout unlike the shipped ones: modules selected by address bits, GRB chains, serpentine."""
    import subprocess
    import sys

    path = tmp_path / "simsel64.json"
    r = subprocess.run([sys.executable, "-m", "latpanel", "layout", "new", "simsel64", "--cells", "64",
                        "--modules", "2x2", "--module-size", "80x80", "--addressing", "select",
                        "--color-order", "GRB", "--order", "serpentine", "-o", str(path)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    board = board_from_layout(str(path))
    layout = load_layout(str(path))
    assert board.rows == 4 * layout.scan_lines and board.row_bits == layout.drive["chain"]["length"]
    assert board.row_address[layout.scan_lines] == 1 << layout.drive["address_bits"]
    with SimPanel(str(path)) as p:
        host = Host(p)
        host.hello()
        cells = np.random.default_rng(2).integers(0, 256, size=(256, 3), dtype=np.uint8)
        host.frame(8, cells)
        light = host.until_shown(8)
        depth = p.stats()["bit_depth"]
        codes = CIE_LEVELS[cells] >> (16 - depth)
        assert np.abs(light - codes / ((1 << depth) - 1)).max() < 1e-12
        assert p.stats()["violations"] == 0


def test_simulators_started_at_once_share_one_build(tmp_path):
    """Three processes that need the same, not yet built library at once (three `latpanel sim` in
    three terminals): all get a working library, built once, and none sees the others'
    half-written files."""
    import subprocess
    import sys

    cache = tmp_path / "cache"
    env = {**os.environ, "LATPANEL_CACHE_DIR": str(cache)}
    code = ("import sys; from latpanel.sim.engine import SimPanel\n"
            "with SimPanel(sys.argv[1]) as p: assert p.board.cells == 256")
    procs = [subprocess.Popen([sys.executable, "-c", code, str(ROOT / "hw_layouts" / "hex256.json")],
                              stderr=subprocess.PIPE, text=True, env=env) for _ in range(3)]
    results = [(p.wait(timeout=600), p.stderr.read()) for p in procs]
    assert all(status == 0 for status, _ in results), results
    built = [p.name for p in (cache / "native").iterdir() if not p.name.startswith(".")]
    assert len(built) == 1 and built[0].startswith("lpsim-") and ".tmp" not in built[0], built


def test_a_changed_layout_gets_a_library_of_its_own_and_the_old_one_stays_valid(tmp_path, monkeypatch):
    """The library is named by what it is built from: a layout edited (here: another budget, which
    the generated header carries) builds anew, and going back finds the first library again."""
    import json

    from latpanel.sim.build import sim_library

    monkeypatch.setenv("LATPANEL_CACHE_DIR", str(tmp_path / "cache"))
    layout = tmp_path / "panel.json"
    document = json.loads((ROOT / "hw_layouts" / "hex256.json").read_text())
    layout.write_text(json.dumps(document))
    first = sim_library(layout)
    document["power"]["budget_ma"] -= 100
    layout.write_text(json.dumps(document))
    second = sim_library(layout)
    assert second != first and second.is_file() and first.is_file()
    document["power"]["budget_ma"] += 100
    layout.write_text(json.dumps(document))
    assert sim_library(layout) == first
