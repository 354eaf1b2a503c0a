"""Frames through the link model into the simulated panel: the sim:// URL, bit errors, disconnect,
UART pacing. Against the real engine (latpanel.sim.engine) when it is there, else the test double."""
import zlib
from pathlib import Path

import numpy as np
import pytest
import serial

import latpanel.sim.serial_url  # noqa: F401  (registers sim://)
from latpanel.protocol import Packet, StreamDecoder, decode_packet, wire
from latpanel.protocol.constants import MsgType, PixelFormat
from latpanel.protocol.frames import frame_packets, pack_cells
from latpanel.protocol.messages import Ack, Credit, Hello, Info, Nak
from latpanel.sim.link import NS, LinkConfig
from latpanel.sim.output import Recorder
from latpanel.sim.runner import SimRunner

ROOT = Path(__file__).resolve().parent.parent
HEX256 = ROOT / "hw_layouts" / "hex256.json"
TOL = 10  # perceived_uint8 is the colour sent "within LUT rounding" at the displayed bit depth


def make_runner(config=None, **kw):
    return SimRunner(str(HEX256), config, **kw)


class Host:
    """A minimal host on a runner stepped synchronously: sends frames, collects replies."""

    def __init__(self, runner, max_payload=1024):
        self.runner, self.max_payload = runner, max_payload
        self.seq = 0
        self.decoder = StreamDecoder(1024)
        self.replies = []
        self.errors = 0

    def send(self, data):
        self.runner.write(data)

    def frame_bytes(self, fid, cells):
        out = b"\x00"
        for msg in frame_packets(fid, cells, PixelFormat.RGB888, self.max_payload):
            out += wire(msg, self.seq & 0xFFFF)
            self.seq += 1
        return out

    def step(self, ns):
        self.runner.step(ns)
        for ev in self.decoder.feed(self.runner.read(-1, 0)):
            if isinstance(ev, Packet):
                self.replies.append(decode_packet(ev))
            else:
                self.errors += 1


def test_url_handler_answers_hello(monkeypatch):
    monkeypatch.chdir(ROOT)  # relative layout paths resolve against the current directory
    port = serial.serial_for_url("sim://hw_layouts/hex256.json", timeout=0.05)
    try:
        port.write(b"\x00" + wire(Hello(1), 0))
        dec = StreamDecoder(1024)
        info = None
        for _ in range(100):
            for ev in dec.feed(port.read(4096)):
                if isinstance(ev, Packet) and ev.type == MsgType.INFO:
                    info = decode_packet(ev)
            if info:
                break
        assert isinstance(info, Info)
        from latpanel.layout.load import load_layout

        assert f"{info.layout_id:08x}" == load_layout(str(HEX256)).layout_id
        assert info.cells_per_module * info.module_count == 256
    finally:
        port.close()
    assert not port.is_open


@pytest.mark.parametrize("url, message", [
    ("sim://hw_layouts/nope.json", "no such file"),
    ("sim://tests/layouts_invalid", "invalid layout"),
    ("sim://tests/layouts_invalid/bit_depth.json", "invalid layout"),
    ("sim://hw_layouts/hex256.json?ber=2", "ber='2'"),
    ("sim://hw_layouts/hex256.json?baud=fast", "baud='fast'"),
    ("sim://hw_layouts/hex256.json?colour=red", "unknown parameter 'colour'"),
    ("sim://", "no layout file"),
])
def test_url_handler_refuses_bad_input_with_value_error(monkeypatch, url, message):
    monkeypatch.chdir(ROOT)
    with pytest.raises(ValueError, match=message.replace("?", r"\?")) as err:
        serial.serial_for_url(url)
    assert "\n" not in str(err.value)


def test_url_handler_refuses_an_invalid_layout_file(monkeypatch, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"name": "x"}')
    with pytest.raises(ValueError, match="invalid layout"):
        serial.serial_for_url(f"sim://{bad}")


def test_bit_errors_never_show_a_frame_that_was_not_sent():
    runner = make_runner(LinkConfig(ber=1e-4, seed=1))
    rec = Recorder()
    shown_crcs = []
    runner.add_observer(rec)
    runner.add_observer(lambda r, i, fid: shown_crcs.append((fid, r.panel.stats()["shown_frame_crc"])))
    host = Host(runner)
    rng = np.random.default_rng(5)
    sent = {}
    try:
        host.step(2_000_000)
        for k in range(60):
            fid = k + 1
            cells = rng.integers(0, 256, (256, 3), dtype=np.uint8)
            sent[fid] = cells
            host.send(host.frame_bytes(fid, cells))
            host.step(6_000_000)
        host.step(10_000_000)
        stats = runner.panel.stats()
        counters = runner.link.counters()
    finally:
        runner.close()
    assert counters["to_panel"]["bits_flipped"] > 10  # errors were injected
    assert stats["crc_failures_seen"] > 0 or stats.get("crc_errors", 0) > 0
    data = rec.arrays()
    shown_ids = set(int(f) for f in data["frame_ids"]) - {-1}
    assert len(shown_ids) >= 10, "the CRCs protect, they should not starve the panel"
    assert len(shown_ids) < 60, "some frames must have been hit"
    for fid, cells in zip(data["frame_ids"], data["cells"]):
        expected = np.zeros((256, 3), np.uint8) if fid == -1 else sent[int(fid)]
        assert np.abs(cells.astype(int) - expected).max() <= TOL, f"frame {fid} differs from what was sent"
    # and exactly: the frame on the LEDs at every refresh has the CRC of a frame that was sent
    crcs = {zlib.crc32(pack_cells(c, PixelFormat.RGB888)) for c in sent.values()}
    assert {crc for fid, crc in shown_crcs if fid is not None} <= crcs


def test_frames_after_a_reconnect_are_shown():
    runner = make_runner(LinkConfig(baud=2_000_000))
    host = Host(runner)
    a = np.full((256, 3), 200, np.uint8)
    b = np.zeros((256, 3), np.uint8)
    b[:, 1] = 120
    try:
        host.send(host.frame_bytes(1, a))
        host.step(20_000_000)
        assert runner.panel.stats()["shown_frame_id"] == 1
        runner.disconnect()
        host.send(host.frame_bytes(2, b))  # lost
        host.step(20_000_000)
        assert runner.panel.stats()["shown_frame_id"] == 1
        assert runner.link.counters()["to_panel"]["bytes_lost"] > 0
        runner.reconnect()
        host.send(host.frame_bytes(3, b))
        host.step(20_000_000)
        assert runner.panel.stats()["shown_frame_id"] == 3
        assert np.abs(runner.panel.perceived_uint8().astype(int) - b).max() <= TOL
        assert any(isinstance(m, (Ack, Credit)) and getattr(m, "frame_id", getattr(m, "shown_frame_id", None)) == 3
                   for m in host.replies)
    finally:
        runner.close()


def test_at_115200_baud_a_frame_takes_its_wire_time():
    baud = 115200
    runner = make_runner(LinkConfig(baud=baud))
    host = Host(runner)
    seen = []
    runner.add_observer(lambda r, i, fid: seen.append((r.panel.now_ns, fid)))
    cells = np.full((256, 3), 90, np.uint8)
    try:
        host.step(1_000_000)
        data = host.frame_bytes(7, cells)
        t0 = runner.now_ns
        host.send(data)
        wire_ns = len(data) * 10 * NS / baud  # ~70 ms for 256 cells
        host.step(int(wire_ns * 1.5) + 20_000_000)
    finally:
        runner.close()
    first = next(t for t, fid in seen if fid == 7)
    assert first - t0 >= wire_ns
    assert first - t0 < wire_ns + 20_000_000  # and not much later: a refresh or so
    assert not any(isinstance(m, Nak) for m in host.replies)


def test_the_runner_thread_keeps_virtual_time_with_its_clock(monkeypatch):
    """The worker thread follows the wall clock it reads, here one the test moves (no wall time is
    measured): virtual time stands while the clock stands, catches up to within a slice when it
    moves, and never runs ahead of it."""
    import time as real_time

    import latpanel.sim.runner as runner_module

    wall = {"ns": 10 ** 12}

    class Clock:
        def __getattr__(self, name):
            return getattr(real_time, name)

        @staticmethod
        def perf_counter_ns():
            return wall["ns"]

    monkeypatch.setattr(runner_module, "time", Clock())
    runner = make_runner(speed=1.0).start()
    try:
        real_time.sleep(0.05)
        v0 = runner.now_ns
        real_time.sleep(0.05)
        assert runner.now_ns == v0  # the clock stood still
        for moved_ns in (300_000_000, 50_000_000, 120_000_000):
            wall["ns"] += moved_ns
            target = v0 + moved_ns
            deadline = real_time.monotonic() + 60  # a bound on a busy machine, not a measurement
            while runner.now_ns < target - runner.slice_ns and real_time.monotonic() < deadline:
                real_time.sleep(0.002)
            real_time.sleep(0.02)
            assert target - runner.slice_ns <= runner.now_ns <= target, (runner.now_ns - target)
            v0 = target
        assert runner.lag_events == 0
    finally:
        runner.close()
