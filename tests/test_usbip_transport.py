"""The `usbip://HOST[:PORT]/BUSID[?interface=cdc|bulk|hid]` transport (latpanel.stream.transport_usbip)
streaming bytes through the loopbacks of usbip_fake.py's device, served by the package's USB/IP
server on a free port: the same interface as the other transports (write, read(timeout), close;
TransportGone when the device goes away, PortUnavailable when it cannot be opened)."""
from __future__ import annotations

import struct
import time

import pytest
from usbip_fake import FakeDevice, fake, server  # noqa: F401  (fixtures)

from latpanel.protocol.hid import REPORT_DATA
from latpanel.stream.transport import PortUnavailable, TransportGone, open_transport
from latpanel.stream.transport_usbip import PortMalformed, find_interface, open_usbip, parse_usbip_url
from latpanel.usbip.descriptors import Configuration
from latpanel.usbip.server import UsbipServer

HOST = "127.0.0.1"
DATA = bytes((k * 7 + k // 256) % 256 for k in range(5000))


def url(server, query: str = "") -> str:
    return f"usbip://{HOST}:{server.port}/1-1" + (f"?interface={query}" if query else "")


def stream_through(t, data: bytes, step: int = 700, deadline_s: float = 60.0) -> bytes:
    """Write data in steps, reading all the while, until as many bytes came back."""
    got = bytearray()
    sent = 0
    end = time.monotonic() + deadline_s
    while len(got) < len(data):
        assert time.monotonic() < end, f"{len(got)} of {len(data)} bytes back"
        if sent < len(data):
            t.write(data[sent:sent + step])
            sent += step
        got += t.read(0.01)
    return bytes(got)


def requests_of(fake, request_type: int, request: int):
    return [struct.unpack("<BBHHH", r)[2:4] for r in fake.requests if r[0] == request_type and r[1] == request]


def test_parse_usbip_urls():
    assert parse_usbip_url("usbip://panel.local/1-1") == ("panel.local", 3240, "1-1", None)
    assert parse_usbip_url("usbip://127.0.0.1:4000/1-2?interface=hid") == ("127.0.0.1", 4000, "1-2", "hid")
    assert parse_usbip_url("usbip://[::1]:3241/2-1.3") == ("::1", 3241, "2-1.3", None)
    for bad in ("usbip://", "usbip://host", "usbip://host/", "usbip://host/1-1/x", "usbip://host:99999/1-1",
                "usbip://host/1-1?interface=serial", "usbip://host/1-1?speed=2"):
        with pytest.raises(PortMalformed, match="--port"):
            parse_usbip_url(bad)
    assert issubclass(PortMalformed, PortUnavailable)


def test_cdc_streams_and_sets_configuration_and_dtr(server, fake):
    t = open_transport(url(server, "cdc"))  # through open_transport, as the commands open ports
    try:
        assert (t.kind, t.name) == ("cdc", url(server, "cdc"))
        assert fake.configuration == 1 and requests_of(fake, 0x00, 9) == [(1, 0)]
        assert fake.line_state == 1 and requests_of(fake, 0x21, 0x22) == [(1, 0)]  # DTR, interface 0
        assert stream_through(t, DATA) == DATA
        assert fake.out_packets[0x01] >= len(DATA) // 64
    finally:
        t.close()


def test_without_interface_the_cdc_one_is_used(server, fake):
    t = open_usbip(url(server))
    try:
        assert t.kind == "cdc" and t.ep_out.address == 0x01
    finally:
        t.close()


def test_vendor_bulk_streams(server, fake):
    t = open_usbip(url(server, "bulk"))
    try:
        assert t.kind == "bulk" and (t.ep_out.address, t.ep_in.address) == (0x02, 0x82)
        assert stream_through(t, DATA) == DATA
        assert requests_of(fake, 0x21, 0x22) == []  # no CDC requests on the vendor interface
    finally:
        t.close()


def test_hid_streams_in_64_byte_reports(server, fake):
    t = open_usbip(url(server, "hid"))
    try:
        assert t.kind == "hid"
        data = DATA[:1000]
        assert stream_through(t, data, step=200) == data
        assert fake.out_packets[0x05] == sum(-(-min(200, 1000 - k) // REPORT_DATA) for k in range(0, 1000, 200))
    finally:
        t.close()


def test_hid_without_an_out_endpoint_sends_set_report():
    fake = FakeDevice(hid_out=False)
    with UsbipServer([fake], host=HOST, port=0) as srv:
        t = open_usbip(f"usbip://{HOST}:{srv.port}/1-1?interface=hid")
        try:
            assert t.ep_out is None
            assert stream_through(t, DATA[:300], step=100) == DATA[:300]
            assert len(requests_of(fake, 0x21, 0x09)) == 3 * 2  # each 100-byte write: reports of 63 and 37
        finally:
            t.close()


def test_find_interface_names_what_the_device_has():
    hid_only = bytes([9, 2, 25, 0, 1, 1, 0, 0x80, 50, 9, 4, 0, 0, 1, 0x03, 0, 0, 0, 7, 5, 0x81, 3, 64, 0, 1])
    config = Configuration.parse(hid_only)
    assert find_interface(config, None)[0] == "hid"
    with pytest.raises(PortUnavailable, match=r"no CDC data interface .*its interfaces: 0: class 03/00/00"):
        find_interface(config, "cdc")


def test_ports_that_cannot_be_opened(server):
    with pytest.raises(PortUnavailable, match="no device 9-9 there .*it exports: 1-1"):
        open_usbip(f"usbip://{HOST}:{server.port}/9-9")
    t = open_usbip(url(server))
    try:
        with pytest.raises(PortUnavailable, match="1-1 is in use"):
            open_usbip(url(server))
    finally:
        t.close()
    closed = UsbipServer([FakeDevice()], host=HOST, port=0).start()
    port = closed.port
    closed.close()
    with pytest.raises(PortUnavailable, match="cannot open"):
        open_usbip(f"usbip://{HOST}:{port}/1-1")


def test_a_server_that_goes_away_is_transport_gone(fake):
    srv = UsbipServer([fake], host=HOST, port=0).start()
    t = open_usbip(f"usbip://{HOST}:{srv.port}/1-1?interface=bulk")
    try:
        t.write(b"ping")
        deadline = time.monotonic() + 20
        got = b""
        while got != b"ping" and time.monotonic() < deadline:
            got += t.read(0.01)
        assert got == b"ping"
        srv.close()
        with pytest.raises(TransportGone, match="usbip://"):
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline:
                t.read(0.01)
                t.write(b"x")
    finally:
        t.close()


def test_latpanel_ports_lists_what_a_usbip_server_exports(server, capsys, monkeypatch):
    """`latpanel ports --usbip HOST:PORT`: each exported device as a usbip:// port with its VID:PID
    (the fake device loops HELLO back, so it is listed as no panel), a server that is not there as
    such; nothing else on this machine is probed (the other port lists emptied)."""
    import json

    from latpanel.cli import main
    from latpanel.stream import discovery

    for name in ("serial_ports", "sim_ptys", "hid_devices", "usb_devices", "sim_usbip_devices"):
        monkeypatch.setattr(discovery, name, lambda: [])
    assert main(["ports", "--json", "--usbip", f"{HOST}:{server.port}", "--usbip", f"{HOST}:1"]) == 0
    listed = {p["port"]: p for p in json.loads(capsys.readouterr().out)}
    mine = listed[url(server)]
    assert (mine["kind"], mine["vid"], mine["pid"], mine["layout_id"]) == ("usbip", "1209", "4c50", None)
    assert "no USB/IP server" in listed[f"usbip://{HOST}:1"]["description"]
