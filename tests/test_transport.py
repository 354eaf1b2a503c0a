"""The transports: USB HID (64-byte reports per SPEC section 6) and USB bulk, each through an
adapter over the simulator's link (hidapi's device API / pyusb's endpoints), and the serial
transport's refusals. No USB device is touched."""
import time

import numpy as np
import pytest
from test_stream_support import HEX256, TOL, watch_panel

from latpanel.layout.load import load_layout
from latpanel.protocol.hid import REPORT_SIZE, to_reports
from latpanel.sim.link import LinkConfig
from latpanel.sim.runner import SimRunner
from latpanel.stream.session import Session
from latpanel.stream.transport import (BulkTransport, HidTransport, PortUnavailable, SimBulkDevice, SimHidDevice,
                                       TransportGone, open_transport)

LAYOUT = load_layout(str(HEX256))


def run_frames(session, n, seed):
    rng = np.random.default_rng(seed)
    sent = {}
    session.on_sent = lambda fid, cells, keepalive: sent.__setitem__(fid, cells)
    for _ in range(n):
        while not session.can_send():
            session.pump(time.monotonic() + 0.001)
        session.submit(rng.integers(0, 256, (256, 3), dtype=np.uint8))
    session.drain(2.0)
    return sent


class RecordingHid(SimHidDevice):
    def __init__(self, runner):
        super().__init__(runner)
        self.reports = []

    def write(self, data):
        self.reports.append(bytes(data))
        return super().write(data)


def test_hid_reports_carry_the_stream_to_the_panel_and_back():
    runner = SimRunner(str(HEX256), LinkConfig(baud=4_000_000)).start()
    dev = RecordingHid(runner)
    seen = watch_panel(runner)
    s = Session(lambda: HidTransport(dev, "hid:sim"), LAYOUT.layout_id, 256)
    try:
        info = s.open()
        assert info.layout_id == int(LAYOUT.layout_id, 16)
        sent = run_frames(s, 12, seed=1)
        s.close(black=False)
    finally:
        runner.close()
    assert s.frames_acked == 12 and s.summary()["naks"] == {}
    # every written report: a 0x00 report id, then [count, count bytes, zero padding]
    for r in dev.reports:
        assert len(r) == REPORT_SIZE + 1 and r[0] == 0 and 0 < r[1] <= 63
        assert not any(r[2 + r[1]:])
    # and the reports are exactly the SPEC's cutting of the stream written
    stream = b"".join(r[2:2 + r[1]] for r in dev.reports)
    assert len(stream) == s.bytes_written
    for fid, cells, _ in seen:
        assert np.abs(cells.astype(int) - sent[fid]).max() <= TOL


def test_hid_read_side_takes_reports_and_a_bad_count_ends_the_partial_frame():
    class Fake:
        def __init__(self, reports):
            self.reports = list(reports)

        def read(self, size, timeout_ms):
            return list(self.reports.pop(0)) if self.reports else []

    stream = bytes(range(1, 200)) + b"\x00"
    bad = bytes([64]) + b"\x01" * 63
    t = HidTransport(Fake([*to_reports(stream[:100]), bad, *to_reports(stream[100:])]))
    got = t.read(0.01)
    assert got == stream[:100] + b"\x00" + stream[100:]


def test_bulk_endpoints_carry_the_byte_stream():
    runner = SimRunner(str(HEX256), LinkConfig(baud=4_000_000)).start()
    dev = SimBulkDevice(runner)
    seen = watch_panel(runner)
    s = Session(lambda: BulkTransport(dev.ep_out, dev.ep_in, "usb:sim"), LAYOUT.layout_id, 256)
    try:
        s.open()
        sent = run_frames(s, 12, seed=2)
        s.close(black=False)
    finally:
        runner.close()
    assert s.frames_acked == 12 and dev.ep_out.transfers >= 12 and dev.ep_in.transfers >= 12
    assert seen and all(np.abs(c.astype(int) - sent[f]).max() <= TOL for f, c, _ in seen)


def test_a_failing_usb_device_is_transport_gone():
    class Gone:
        wMaxPacketSize = 64

        def write(self, data, timeout_ms=0):
            raise OSError("No such device")

        def read(self, size, timeout_ms=0):
            raise OSError("No such device")

    t = BulkTransport(Gone(), Gone())
    with pytest.raises(TransportGone):
        t.write(b"x")
    with pytest.raises(TransportGone):
        t.read(0.01)


@pytest.mark.parametrize("port, message", [
    ("/dev/ttyNOPE0", "cannot open /dev/ttyNOPE0"),
    ("sim://nope.json", "no such file"),
    ("hid:zz:11", "VID:PID"),
    ("usb:1209:zz", "VID:PID"),
    ("usb:1209:0001", "cannot open usb:1209:0001"),
    ("hid:1209:0001", "cannot open hid:1209:0001"),
])
def test_ports_that_cannot_be_opened(port, message):
    with pytest.raises(PortUnavailable, match=message) as err:
        open_transport(port)
    assert "\n" not in str(err.value)
