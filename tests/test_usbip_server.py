"""The USB/IP server (latpanel.usbip.server) exporting the in-test device of usbip_fake.py, driven by
the package's client and, for the bytes of the replies and for RET_UNLINK, by a raw socket speaking
the packets built by hand. Servers listen on port 0 (a free port): another run may be testing at
the same time. Nothing here measures time: waits are for a state, with a generous deadline.

The pacing (19 bulk packets per 1 ms frame, one interrupt packet per bInterval) is checked by
driving the URB scheduler's frames directly with given clock values."""
from __future__ import annotations

import socket
import struct
import threading
import time

import pytest
from usbip_fake import (BCD_DEVICE, PID, VID, FakeDevice, configuration_descriptor, device_descriptor,  # noqa: F401
                        fake, server)  # fixtures

from latpanel.usbip import wire
from latpanel.usbip.client import (Disconnected, ImportRefused, Stalled, UrbFailed, UrbTimeout, UsbipDevice,
                                   list_devices)
from latpanel.usbip.descriptors import Configuration, setup_packet
from latpanel.usbip.pacing import UNPACED, FrameClock, FullSpeedPacing
from latpanel.usbip.scheduler import UrbScheduler
from latpanel.usbip.server import UsbipServer

HOST = "127.0.0.1"


def wait_until(predicate, what: str, deadline_s: float = 20.0) -> None:
    end = time.monotonic() + deadline_s
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError(f"still not {what} after {deadline_s} s")
        time.sleep(0.001)


@pytest.fixture
def dev(server):
    d = UsbipDevice.open(HOST, "1-1", server.port)
    yield d
    d.close()


# ---- devlist and import

def test_devlist_is_filled_from_the_descriptors(server):
    (d,) = list_devices(HOST, server.port)
    assert (d.busid, d.busnum, d.devnum, d.speed) == ("1-1", 1, 2, 2)
    assert (d.id_vendor, d.id_product, d.bcd_device) == (VID, PID, BCD_DEVICE)
    assert (d.device_class, d.device_subclass, d.device_protocol) == (0xEF, 0x02, 0x01)
    assert (d.configuration_value, d.num_configurations, d.num_interfaces) == (1, 1, 4)
    assert [(i.interface_class, i.interface_subclass, i.interface_protocol) for i in d.interfaces] == [
        (0x02, 0x02, 0x01), (0x0A, 0x00, 0x00), (0xFF, 0x00, 0x00), (0x03, 0x00, 0x00)]
    assert d.path == "/latpanel/usb1/1-1"


def test_several_devices_get_busids_in_order():
    with UsbipServer([FakeDevice(), FakeDevice()], host=HOST, port=0) as srv:
        assert [(d.busid, d.devnum) for d in list_devices(HOST, srv.port)] == [("1-1", 2), ("1-2", 3)]
    with UsbipServer({"3-7": FakeDevice()}, host=HOST, port=0) as srv:
        assert [d.busid for d in list_devices(HOST, srv.port)] == ["3-7"]


def test_import_resets_and_addresses_the_device_and_holds_it(server, fake):
    d = UsbipDevice.open(HOST, "1-1", server.port)
    try:
        assert fake.resets == 1 and fake.address == 2
        assert d.record.devid == (1 << 16) | 2
        listed = list_devices(HOST, server.port)[0]
        assert d.record == listed.__class__(**{**listed.__dict__, "interfaces": ()})
        with pytest.raises(ImportRefused, match="1-1"):
            UsbipDevice.open(HOST, "1-1", server.port)  # in use
        with pytest.raises(ImportRefused, match="9-9"):
            UsbipDevice.open(HOST, "9-9", server.port)
    finally:
        d.close()
    wait_until(lambda: server.devices["1-1"].session is None, "released by the server")
    with UsbipDevice.open(HOST, "1-1", server.port):
        assert fake.resets == 2


# ---- EP0

def test_get_descriptor_through_control(dev):
    assert dev.control(setup_packet(0x80, 6, 0x0100, 0, 18), 18) == device_descriptor()
    assert dev.control(setup_packet(0x80, 6, 0x0100, 0, 8), 8) == device_descriptor()[:8]
    head = dev.control(setup_packet(0x80, 6, 0x0200, 0, 9), 9)
    total = int.from_bytes(head[2:4], "little")
    assert dev.control(setup_packet(0x80, 6, 0x0200, 0, total), total) == configuration_descriptor()
    string = dev.control(setup_packet(0x80, 6, 0x0302, 0x0409, 255), 255)
    assert string == bytes([22, 3]) + "fake panel".encode("utf-16-le")


def test_control_out_and_a_stall(dev, fake):
    assert dev.control(setup_packet(0x00, 9, 1), b"") == b""
    assert fake.configuration == 1
    with pytest.raises(Stalled) as stall:
        dev.control(setup_packet(0xC0, 0x42, 0, 0, 4), 4)  # a vendor request the device does not know
    assert stall.value.status == -32
    assert dev.control(setup_packet(0x80, 8, 0, 0, 1), 1) == b"\x01"  # EP0 works on after a STALL


def test_port_reset_request_is_a_bus_reset(dev, fake):
    before = fake.resets
    dev.control(setup_packet(0x23, 0x03, 4, 1), b"")  # SetPortFeature(PORT_RESET)
    assert fake.resets == before + 1


# ---- bulk and interrupt

def test_bulk_loopback(server):
    with UsbipServer([FakeDevice(fifo_size=4096)], host=HOST, port=0) as srv, \
            UsbipDevice.open(HOST, "1-1", srv.port) as d:
        data = bytes(range(256)) * 3 + b"tail"  # 772 bytes: twelve full packets and a short one
        assert d.bulk_out(0x01, data) == len(data)
        assert d.bulk_in(0x81, 1024) == data  # the short packet ends the transfer


def test_an_in_urb_waits_through_naks_until_data_comes(dev, fake):
    urb = dev.submit(0x82, wire.DIR_IN, 64)
    wait_until(lambda: fake.naks.get(0x82, 0) >= 3, "NAKed three times")
    assert not urb.done
    dev.bulk_out(0x02, b"hello")
    assert urb.wait(20) and urb.check().data == b"hello"


def test_an_out_urb_is_retried_while_the_device_naks(dev, fake):
    data = bytes(k % 251 for k in range(640))  # the FIFO holds 256
    urb = dev.submit(0x01, wire.DIR_OUT, data=data)
    wait_until(lambda: fake.naks.get(0x01, 0) >= 2, "NAKed by the full FIFO")
    assert not urb.done and len(fake.fifos[0x01]) == 256
    got = bytearray()
    while len(got) < len(data):
        got += dev.bulk_in(0x81, 64, timeout=20)
    assert got == data
    assert urb.wait(20) and urb.check().actual_length == 640


def test_urbs_on_one_endpoint_complete_in_order(dev):
    urbs = [dev.submit(0x82, wire.DIR_IN, 64) for _ in range(3)]
    dev.bulk_out(0x02, b"A" * 64 + b"B" * 64 + b"C" * 10)
    assert [u.wait(20) and u.check().data for u in urbs] == [b"A" * 64, b"B" * 64, b"C" * 10]


def test_a_halted_endpoint_is_epipe_and_a_missing_one_enoent(dev):
    with pytest.raises(Stalled) as stall:
        dev.bulk_in(0x84, 64)
    assert stall.value.status == -wire.EPIPE
    with pytest.raises(UrbFailed) as missing:
        dev.bulk_out(0x07, b"x")
    assert missing.value.status == -wire.ENOENT
    assert dev.control(setup_packet(0x80, 8, 0, 0, 1), 1) == b"\x00"


def test_unlink_of_a_pending_in_urb(dev, fake):
    urb = dev.submit(0x82, wire.DIR_IN, 64)
    wait_until(lambda: fake.naks.get(0x82, 0) >= 1, "NAKed")
    assert dev.unlink(urb) is True  # RET_UNLINK -ECONNRESET
    assert urb.status == -wire.ECONNRESET
    dev.bulk_out(0x02, b"abc")
    assert dev.bulk_in(0x82, 64) == b"abc"  # the unlinked URB took nothing
    assert dev.alive  # no RET_SUBMIT for the unlinked URB came (the client drops the link on one)


def test_bulk_in_unlinks_on_timeout(dev, fake):
    with pytest.raises(UrbTimeout):
        dev.bulk_in(0x82, 64, timeout=0.01)
    dev.bulk_out(0x02, b"later")
    assert dev.bulk_in(0x82, 64) == b"later"


def test_hid_reports_through_the_interrupt_endpoints(dev):
    report = bytes([5]) + b"hello" + bytes(58)
    assert dev.interrupt_out(0x05, report) == 64
    assert dev.interrupt_in(0x85, 64) == report


def test_closing_the_server_disconnects_the_client(fake):
    srv = UsbipServer([fake], host=HOST, port=0).start()
    d = UsbipDevice.open(HOST, "1-1", srv.port)
    pending = d.submit(0x82, wire.DIR_IN, 64)
    srv.close()
    assert pending.wait(20)
    with pytest.raises(Disconnected):
        pending.check()
    with pytest.raises(Disconnected):
        d.bulk_in(0x82, 64)
    d.close()


class ResettingDevice(FakeDevice):
    """A device that leaves the bus (DeviceGone) once `gone` is set, until its next bus reset, as
    a board does when it resets: calls after it are counted, so none may reach it."""

    def __init__(self):
        super().__init__()
        self.gone = False
        self.calls_while_gone = 0

    def bus_reset(self):
        self.gone = False
        super().bus_reset()

    def transfer_in(self, ep, max_len):
        if self.gone:
            from latpanel.usbip.backend import DeviceGone

            self.calls_while_gone += 1
            raise DeviceGone("reset")
        return super().transfer_in(ep, max_len)


def test_a_device_that_leaves_the_bus_ends_the_import_and_can_be_imported_again():
    device = ResettingDevice()
    with UsbipServer([device], host=HOST, port=0) as srv:
        d = UsbipDevice.open(HOST, "1-1", srv.port)
        pending = d.submit(0x82, wire.DIR_IN, 64)
        wait_until(lambda: device.naks.get(0x82, 0) >= 1, "polled")
        device.gone = True
        assert pending.wait(20)
        with pytest.raises(Disconnected):  # no RET_SUBMIT: the connection closed under it
            pending.check()
        d.close()
        assert device.calls_while_gone == 1  # the scheduler stopped at the first DeviceGone
        wait_until(lambda: srv.devices["1-1"].session is None, "released by the server")
        with UsbipDevice.open(HOST, "1-1", srv.port) as again:  # a new import: bus reset, the device back
            assert again.bulk_out(0x02, b"back") == 4 and again.bulk_in(0x82, 64) == b"back"


# ---- the raw bytes of the server's replies, and RET_UNLINK 0

def recv_exact(sock, n):
    out = b""
    while len(out) < n:
        chunk = sock.recv(n - len(out))
        assert chunk, "the server closed the connection"
        out += chunk
    return out


def test_raw_exchange_and_unlink_answers(server):
    with socket.create_connection((HOST, server.port), timeout=20) as s:
        s.sendall(bytes.fromhex("01118003" "00000000") + b"1-1" + bytes(29))  # OP_REQ_IMPORT
        reply = recv_exact(s, 0x140)
        assert reply[:8] == bytes.fromhex("01110003" "00000000") and reply[0x108:0x10B] == b"1-1"
        # CMD_SUBMIT seqnum 1: GET_DESCRIPTOR(device), 18 bytes, EP0 IN, devid 0x00010002
        cmd = struct.pack(">IIIII", 1, 1, 0x00010002, 1, 0) + struct.pack(">IIiii", 0, 18, 0, 0, 0) \
            + bytes([0x80, 6, 0, 1, 0, 0, 18, 0])
        s.sendall(cmd)
        ret = recv_exact(s, 0x30 + 18)
        assert ret[:0x30] == struct.pack(">IIIII", 3, 1, 0, 0, 0) + struct.pack(">iIiii", 0, 18, 0, 0, 0) + bytes(8)
        assert ret[0x30:] == device_descriptor()
        # CMD_UNLINK seqnum 2 of the completed seqnum 1: RET_UNLINK status 0
        s.sendall(struct.pack(">IIIII", 2, 2, 0x00010002, 0, 0) + struct.pack(">I", 1) + bytes(24))
        assert recv_exact(s, 0x30) == struct.pack(">IIIII", 4, 2, 0, 0, 0) + struct.pack(">i", 0) + bytes(24)
        # CMD_SUBMIT seqnum 3: bulk IN on endpoint 2, which has no data; unlinked by seqnum 4
        s.sendall(struct.pack(">IIIII", 1, 3, 0x00010002, 1, 2) + struct.pack(">IIiii", 0, 64, 0, 0, 0) + bytes(8))
        s.sendall(struct.pack(">IIIII", 2, 4, 0x00010002, 1, 0) + struct.pack(">I", 3) + bytes(24))
        assert recv_exact(s, 0x30) == struct.pack(">IIIII", 4, 4, 0, 0, 0) + struct.pack(">i", -104) + bytes(24)
        # no RET_SUBMIT for seqnum 3: the next reply is seqnum 5's
        s.sendall(struct.pack(">IIIII", 1, 5, 0x00010002, 1, 0) + struct.pack(">IIiii", 0, 1, 0, 0, 0)
                  + bytes([0x80, 8, 0, 0, 0, 0, 1, 0]))
        assert recv_exact(s, 0x31)[:8] == struct.pack(">II", 3, 5)


def test_a_malformed_command_closes_the_connection(server):
    with socket.create_connection((HOST, server.port), timeout=20) as s:
        s.sendall(bytes.fromhex("01118003" "00000000") + b"1-1" + bytes(29))
        recv_exact(s, 0x140)
        s.sendall(struct.pack(">IIIII", 9, 1, 0, 0, 0) + bytes(28))  # command 9
        assert s.recv(1) == b""
    wait_until(lambda: server.devices["1-1"].session is None, "released by the server")


# ---- pacing: frames driven by hand

class Frames:
    """An URB scheduler whose frames the test runs itself: serve(now) is one pass of its thread."""

    def __init__(self, fake, pacing=FullSpeedPacing()):
        self.replies: list[bytes] = []
        self.lock = threading.RLock()
        self.sched = UrbScheduler(fake, self.lock, Configuration.parse(fake.configuration_descriptor()), pacing,
                                  self.replies.append)
        self.clock = FrameClock(pacing, 0.0)

    def out(self, ep, n_packets, seqnum=1):
        data = bytes(64 * n_packets)
        self.sched.submit(wire.CmdSubmit(seqnum, 0, wire.DIR_OUT, ep, length=len(data), data=data))

    def serve(self, now):
        with self.lock:
            self.clock.advance(now)
            self.sched._service(self.clock)


def test_a_frame_carries_at_most_19_bulk_packets():
    fake = FakeDevice(fifo_size=1 << 20)
    f = Frames(fake)
    f.out(0x01, 60)
    f.serve(0.0)
    assert fake.out_packets[0x01] == 19
    f.serve(0.0005)  # the same frame: its budget is spent
    assert fake.out_packets[0x01] == 19
    f.serve(0.0010)
    assert fake.out_packets[0x01] == 38
    f.serve(0.0100)  # nine frames late: the budget of four (burst_frames), not of nine
    assert fake.out_packets[0x01] == 60 and len(f.replies) == 1  # done: 22 packets were left
    f.out(0x01, 100, seqnum=2)
    f.clock.idle()  # what the scheduler's thread does when nothing was pending
    f.serve(0.5)
    assert fake.out_packets[0x01] == 60 + 19  # after an idle spell: one frame's budget


def test_bulk_endpoints_share_the_frame_and_unpaced_moves_everything():
    fake = FakeDevice(fifo_size=1 << 20)
    f = Frames(fake)
    f.out(0x01, 30, seqnum=1)
    f.out(0x02, 30, seqnum=2)
    f.serve(0.0)
    assert fake.out_packets[0x01] + fake.out_packets[0x02] == 19
    assert abs(fake.out_packets[0x01] - fake.out_packets[0x02]) <= 1  # round-robin
    fake = FakeDevice(fifo_size=1 << 20)
    f = Frames(fake, UNPACED)
    f.out(0x01, 300)
    f.serve(0.0)
    assert fake.out_packets[0x01] == 300


def test_an_interrupt_endpoint_gets_one_packet_per_binterval():
    fake = FakeDevice()
    f = Frames(fake)
    for k in range(3):
        fake.reports.append(bytes([k]) * 64)
        f.sched.submit(wire.CmdSubmit(10 + k, 0, wire.DIR_IN, 5, length=64))
    f.serve(0.0)
    f.serve(0.0003)
    assert len(f.replies) == 1  # bInterval 1: one per frame
    f.serve(0.0011)
    f.serve(0.0021)
    assert [wire.decode_reply(r, is_in=True).data[0] for r in f.replies] == [0, 1, 2]


def test_the_pacing_limit_is_full_speeds():
    assert FullSpeedPacing().bulk_bytes_per_second() == 19 * 64 * 1000
    assert UNPACED.bulk_bytes_per_second() is None
