"""The STM32F4 application's USB device (firmware/ports/stm32f4/usb_otg_fs.c under the portable USB
core) on the emulated board: the real latpanel-full.bin on the OTG_FS model (latpanel/emu/native_otg_fs.c),
driven through latpanel.emu.usb.EmulatedUsbDevice as a host controller drives a device.

Expected values come from USB 2.0 chapter 9 and the class specifications (CDC 1.2, HID 1.11), from
firmware/src/usb/lp_usb_config.h (what the device is: CDC-ACM and HID, no vendor interface on this
board, whose OTG_FS has three IN endpoints besides EP0), from the layout tool (the layout id in the
product string) and from the emulated chip's UID (latpanel.emu.stm32f4.sysmem), not from the
firmware's descriptor tables. Nothing is timed: emulated time moves only as the host talks."""
from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("unicorn")
if shutil.which("arm-none-eabi-gcc") is None:
    pytest.skip("arm-none-eabi-gcc not installed", allow_module_level=True)

from test_emu_stm32f4 import image, layout_id  # noqa: E402,F401  (the image fixture, the layout id: one copy)

from latpanel.emu.panel import EmulatedPanel  # noqa: E402
from latpanel.emu.stm32f4.otg_fs import ACK, NONE  # noqa: E402
from latpanel.emu.stm32f4.sysmem import DEFAULT_UID  # noqa: E402
from latpanel.emu.usb import UsbNoAnswer  # noqa: E402
from latpanel.protocol import Packet, StreamDecoder, decode_packet, wire  # noqa: E402
from latpanel.protocol.constants import ErrorCode, PixelFormat  # noqa: E402
from latpanel.protocol.frames import frame_packets  # noqa: E402
from latpanel.protocol.hid import HidDecoder, to_reports  # noqa: E402
from latpanel.protocol.messages import Ack, GetStats, Hello, Info, Nak, Stats  # noqa: E402
from latpanel.usbip.backend import DeviceGone, EndpointHalted, UsbDeviceBackend  # noqa: E402
from latpanel.usbip.descriptors import (BULK, CLASS_CDC, CLASS_CDC_DATA, CLASS_HID, CLASS_VENDOR,  # noqa: E402
                                        CLEAR_FEATURE, CONFIGURATION, GET_CONFIGURATION, GET_DESCRIPTOR,
                                        GET_STATUS, INTERRUPT, SET_ADDRESS, SET_CONFIGURATION, SET_FEATURE, STRING,
                                        Configuration, DeviceDescriptor, cdc_union_control, setup_packet)

ROOT = Path(__file__).resolve().parents[1]
HEX256 = ROOT / "hw_layouts" / "hex256.json"
MS = 1_000_000  # ns
BOARD_STM32F4 = 2
EP_NOTIFY, EP_CDC_OUT, EP_CDC_IN, EP_HID_OUT, EP_HID_IN = 0x81, 0x02, 0x82, 0x03, 0x83  # lp_usb_config.h




def string(dev, index: int) -> str:
    d = dev.control(setup_packet(0x80, GET_DESCRIPTOR, STRING << 8 | index, 0x0409, 255), b"")
    assert d is not None and d[1] == STRING and d[0] == len(d) and len(d) % 2 == 0, d
    return d[2:].decode("utf-16-le")


def enumerate_(dev, address: int = 5) -> Configuration:
    """What a host does: reset, the device descriptor, an address, the configuration, configured."""
    dev.bus_reset()
    DeviceDescriptor.parse(dev.device_descriptor())
    assert dev.control(setup_packet(0x00, SET_ADDRESS, address), b"") == b""
    config = Configuration.parse(dev.configuration_descriptor())
    assert dev.control(setup_packet(0x00, SET_CONFIGURATION, config.value), b"") == b""
    return config


class UsbHost:
    """The protocol over one of the device's stream interfaces: CDC's bulk pipes (raw bytes) or
    HID's interrupt pipes (SPEC section 6's 64-byte reports)."""

    def __init__(self, dev, kind: str) -> None:
        self.dev, self.kind = dev, kind
        self.seq = 0
        self.replies: list = []
        self.decoder = StreamDecoder(1100) if kind == "cdc" else HidDecoder(1100)

    def send(self, *messages) -> None:
        data = b"\x00" + b"".join(wire(m, (self.seq + k) & 0xFFFF) for k, m in enumerate(messages))
        self.seq += len(messages)
        if self.kind == "cdc":
            packets = [data[k:k + 64] for k in range(0, len(data), 64)]
            if len(data) % 64 == 0:
                packets.append(b"")  # a bulk transfer ends with a short packet
            ep = EP_CDC_OUT
        else:
            packets, ep = to_reports(data), EP_HID_OUT
        for p in packets:
            for _ in range(2000):  # NAKed while the device has no room (each try runs it 0.2 ms)
                if self.dev.transfer_out(ep, p):
                    break
            else:
                raise AssertionError(f"endpoint 0x{ep:02x} NAKed for 400 ms of emulated time")

    def poll(self) -> None:
        ep = EP_CDC_IN if self.kind == "cdc" else EP_HID_IN
        data = self.dev.transfer_in(ep, 64)
        if not data:
            return
        events = self.decoder.feed(data) if self.kind == "cdc" else self.decoder.feed_report(data)
        for e in events:
            if isinstance(e, Packet):
                self.replies.append(decode_packet(e))

    def until(self, kind, polls: int = 2000):
        for _ in range(polls):
            found = [r for r in self.replies if isinstance(r, kind)]
            if found:
                return found[-1]
            self.poll()
        raise AssertionError(f"no {kind.__name__} in {polls} IN polls: {self.replies[-5:]}")


@pytest.fixture
def board(image):
    panel = EmulatedPanel(HEX256, image)
    yield panel
    panel.close()


def test_it_is_a_usb_device_backend_and_enumerates_as_cdc_and_hid(board):
    dev = board.usb_device()
    assert isinstance(dev, UsbDeviceBackend)
    dev.bus_reset()
    d = dev.device_descriptor()
    desc = DeviceDescriptor.parse(d)
    # USB 2.0 table 9-8; an IAD composite: class EF/02/01 (the IAD ECN); EP0 64 bytes at full speed
    assert d[0] == 18 and d[1] == 1 and desc.bcd_usb == 0x0200
    assert (desc.device_class, desc.device_subclass, desc.device_protocol) == (0xEF, 0x02, 0x01)
    assert desc.max_packet0 == 64 and (desc.id_vendor, desc.id_product) == (0x1209, 0x4C50)
    assert desc.bcd_device == 0x0010  # firmware 0.1.0 (lp_core.h) as BCD 0xMMmp
    assert desc.num_configurations == 1 and 0 not in (desc.i_manufacturer, desc.i_product, desc.i_serial)
    raw = dev.configuration_descriptor()
    config = Configuration.parse(raw)
    assert raw[1] == CONFIGURATION and raw[2] | raw[3] << 8 == len(raw)
    assert raw[7] & 0x80 and raw[7] & 0x40 and raw[8] == 50  # reserved bit, self-powered, 100 mA
    classes = {i.number: i.interface_class for i in config.interfaces}
    assert classes == {0: CLASS_CDC, 1: CLASS_CDC_DATA, 2: CLASS_HID} and CLASS_VENDOR not in classes.values()
    eps = config.endpoints()
    assert sorted(eps) == sorted([EP_NOTIFY, EP_CDC_OUT, EP_CDC_IN, EP_HID_OUT, EP_HID_IN])
    assert max(e.number for e in eps.values()) <= 3  # OTG_FS: EP0 and endpoints 1..3 (RM0090 34.2)
    assert (eps[EP_NOTIFY].type, eps[EP_NOTIFY].max_packet) == (INTERRUPT, 16)
    assert all(eps[a].type == BULK and eps[a].max_packet == 64 and eps[a].interval == 0 for a in (0x02, 0x82))
    assert all(eps[a].type == INTERRUPT and eps[a].max_packet == 64 and eps[a].interval == 1 for a in (0x03, 0x83))
    # the interface association binds CDC's two interfaces, its function being the first one's
    # (IAD ECN 9.X.Y); that one is CDC's abstract control model (CDC 1.2 tables 4 and 16)
    comm = next(i for i in config.interfaces if i.number == 0)
    assert (comm.interface_class, comm.interface_subclass) == (0x02, 0x02)
    iad = raw.find(bytes([8, 11]))
    assert iad > 0 and raw[iad + 2:iad + 7] == bytes([0, 2, 0x02, 0x02, comm.interface_protocol])
    assert cdc_union_control(config, 1) == 0
    # strings (9.6.7): LANGID English (US); the serial is the chip's 96-bit UID, 24 hex digits in
    # address order (RM0090 39.1); the product names the layout and its id
    langid = dev.control(setup_packet(0x80, GET_DESCRIPTOR, STRING << 8, 0, 255), b"")
    assert langid == bytes([4, 3, 0x09, 0x04])
    assert string(dev, desc.i_serial) == DEFAULT_UID.hex().upper()
    assert string(dev, desc.i_product) == f"latpanel hex256 {layout_id():08x}"
    assert string(dev, desc.i_manufacturer) == "latpanel"
    assert dev.toggle_errors == 0


def test_set_address_and_set_configuration_change_the_device_state(board):
    dev = board.usb_device()
    otg = board.chip.otg_fs
    dev.bus_reset()
    assert otg.address == 0 and otg.read(0x800, 4) >> 4 & 0x7F == 0
    assert dev.control(setup_packet(0x00, SET_ADDRESS, 42), b"") == b""
    # DCFG.DAD holds it, and the device answers on it, no longer on 0 (USB 2.0 9.4.6)
    assert otg.address == 42 and otg.read(0x800, 4) >> 4 & 0x7F == 42
    assert otg.setup(0, setup_packet(0x80, GET_STATUS, 0, 0, 2)) == NONE
    # Address state: not configured; the data endpoints are not there (no handshake at all)
    assert dev.control(setup_packet(0x80, GET_CONFIGURATION, 0, 0, 1), b"") == b"\x00"
    with pytest.raises(UsbNoAnswer):
        dev.transfer_out(EP_CDC_OUT, b"\x00")
    config = Configuration.parse(dev.configuration_descriptor())
    assert dev.control(setup_packet(0x00, SET_CONFIGURATION, config.value), b"") == b""
    assert dev.control(setup_packet(0x80, GET_CONFIGURATION, 0, 0, 1), b"") == bytes([config.value])
    assert dev.control(setup_packet(0x80, GET_STATUS, 0, 0, 2), b"") == b"\x01\x00"  # self-powered
    # configured: the endpoints answer (an IN with nothing to send NAKs)
    assert dev.transfer_out(EP_CDC_OUT, b"\x00") is True
    assert dev.transfer_in(EP_CDC_IN, 64) is None
    # deconfigured again: gone
    assert dev.control(setup_packet(0x00, SET_CONFIGURATION, 0), b"") == b""
    with pytest.raises(UsbNoAnswer):
        dev.transfer_in(EP_CDC_IN, 64)
    assert dev.toggle_errors == 0


def test_an_unsupported_request_stalls_and_the_next_setup_is_answered(board):
    dev = board.usb_device()
    enumerate_(dev)
    stalls = board.chip.otg_fs.counters()["stalls"]
    assert dev.control(setup_packet(0x80, 0x55, 0, 0, 4), b"") is None  # no such standard request
    assert dev.control(setup_packet(0xC0, 0x7E, 0, 0, 8), b"") is None  # no vendor requests here
    assert dev.control(setup_packet(0x80, GET_DESCRIPTOR, 0x0F << 8, 0, 5), b"") is None  # no BOS
    assert board.chip.otg_fs.counters()["stalls"] >= stalls + 3
    assert dev.control(setup_packet(0x80, GET_CONFIGURATION, 0, 0, 1), b"") == b"\x01"


def test_hello_over_cdc_is_answered_with_info_on_cdc_and_not_on_the_uart(board):
    dev = board.usb_device()
    enumerate_(dev)
    board.read()  # the boot flush (a 0x00) went to USART1: no USB host had sent yet
    host = UsbHost(dev, "cdc")
    host.send(Hello(host_version=1))
    info = host.until(Info)
    assert info.board_id == BOARD_STM32F4 and info.layout_id == layout_id() and info.acked_seq == 0
    host.send(GetStats())
    stats = host.until(Stats)
    assert (stats.crc_errors, stats.framing_errors, stats.naks_sent) == (0, 0, 0)
    assert board.read() == b""  # replies go to the link the host sent on
    assert dev.toggle_errors == 0 and board.chip.otg_fs.counters()["toggle_mismatches"] == 0


def test_hello_over_hid_reports_is_answered_in_hid_reports(board):
    dev = board.usb_device()
    enumerate_(dev)
    host = UsbHost(dev, "hid")
    host.send(Hello(host_version=1))
    info = host.until(Info)
    assert info.board_id == BOARD_STM32F4 and info.layout_id == layout_id()
    # a report with a count over 63 is a framing error (SPEC section 6), answered with a NAK
    assert dev.transfer_out(EP_HID_OUT, bytes([64]) + bytes(63))
    nak = host.until(Nak)
    assert nak.error == ErrorCode.FRAMING
    host.send(GetStats())
    assert host.until(Stats).framing_errors == 1
    assert board.read() == b"\x00"  # USART1 got the boot flush only


def test_a_frame_streamed_over_cdc_is_shown_on_the_panel(board):
    dev = board.usb_device()
    enumerate_(dev)
    host = UsbHost(dev, "cdc")
    host.send(Hello(host_version=1))
    info = host.until(Info)
    cells = np.zeros((256, 3), dtype=np.uint8)
    cells[:, 0] = 255  # solid red
    host.send(*frame_packets(1, cells, PixelFormat.RGB888, info.max_payload))
    ack = host.until(Ack)
    assert ack.frame_id == 1 and not [r for r in host.replies if isinstance(r, Nak)], host.replies
    before = board.refreshes
    for _ in range(100):  # two whole refreshes after the frame was taken
        if board.refreshes >= before + 2:
            break
        board.advance(MS)
    light = board.perceived_uint8()
    assert (light[:, 1:] == 0).all() and (light[:, 0] == light[0, 0]).all() and 128 < light[0, 0] <= 255
    host.send(GetStats())
    stats = host.until(Stats)
    assert stats.frames_received == 1 and (stats.crc_errors, stats.frame_crc_errors, stats.naks_sent) == (0, 0, 0)
    assert dev.toggle_errors == 0


def test_a_halted_endpoint_stalls_until_cleared_and_restarts_at_data0(board):
    dev = board.usb_device()
    enumerate_(dev)
    host = UsbHost(dev, "cdc")
    host.send(Hello(host_version=1))
    host.until(Info)
    for ep in (EP_CDC_IN, EP_CDC_OUT):
        assert dev.control(setup_packet(0x02, SET_FEATURE, 0, ep), b"") == b""
        assert dev.control(setup_packet(0x82, GET_STATUS, 0, ep, 2), b"") == b"\x01\x00"
    with pytest.raises(EndpointHalted):
        dev.transfer_in(EP_CDC_IN, 64)
    with pytest.raises(EndpointHalted):
        dev.transfer_out(EP_CDC_OUT, b"\x00")
    for ep in (EP_CDC_IN, EP_CDC_OUT):
        assert dev.control(setup_packet(0x02, CLEAR_FEATURE, 0, ep), b"") == b""
    host.replies.clear()
    host.send(Hello(host_version=1))
    assert host.until(Info).board_id == BOARD_STM32F4
    assert dev.toggle_errors == 0  # both sides went back to DATA0 (USB 2.0 9.4.5)


def test_the_uart_still_answers_and_replies_follow_the_link_last_used(board):
    from latpanel.protocol.framing import StreamDecoder as Decoder

    dev = board.usb_device()
    enumerate_(dev)
    usb = UsbHost(dev, "cdc")
    usb.send(Hello(host_version=1))
    usb.until(Info)
    board.read()
    board.write(b"\x00" + wire(Hello(host_version=1), 7))  # now the UART host speaks
    uart_replies, decoder = [], Decoder(1100)
    for _ in range(50):
        board.advance(MS)
        uart_replies += [decode_packet(e) for e in decoder.feed(board.read()) if isinstance(e, Packet)]
        if any(isinstance(r, Info) for r in uart_replies):
            break
    info = next(r for r in uart_replies if isinstance(r, Info))
    assert info.acked_seq == 7
    usb.replies.clear()
    for _ in range(20):
        usb.poll()
    assert usb.replies == []  # nothing for the UART's HELLO on USB
    usb.send(Hello(host_version=1))  # and back to USB
    assert usb.until(Info).acked_seq == usb.seq - 1


def test_a_chip_reset_takes_the_device_off_the_bus(board):
    dev = board.usb_device()
    enumerate_(dev)
    board.reset()
    with pytest.raises(DeviceGone):
        dev.control(setup_packet(0x80, GET_CONFIGURATION, 0, 0, 1), b"")
    fresh = board.usb_device()  # the board comes back as a new device
    enumerate_(fresh)
    assert fresh.control(setup_packet(0x80, GET_CONFIGURATION, 0, 0, 1), b"") == b"\x01"
    # on the same port (the USB/IP server's backend): the next bus reset takes the new device on
    board.reset()
    with pytest.raises(DeviceGone):
        dev.control(setup_packet(0x80, GET_CONFIGURATION, 0, 0, 1), b"")
    enumerate_(dev)
    assert dev.control(setup_packet(0x80, GET_CONFIGURATION, 0, 0, 1), b"") == b"\x01"


def test_the_model_refuses_the_host_before_the_firmware_connects(image):
    """Fresh from reset the firmware has not started the core: no pull-up, nothing answers; the
    backend runs the board until the device attaches."""
    panel = EmulatedPanel(HEX256, image)
    try:
        otg = panel.chip.otg_fs
        assert otg.attach_problem() is not None
        assert otg.setup(0, setup_packet(0x80, GET_STATUS, 0, 0, 2)) == NONE
        dev = panel.usb_device()
        dev.bus_reset()
        assert otg.attach_problem() is None
        assert otg.setup(0, setup_packet(0x80, GET_STATUS, 0, 0, 2)) == ACK
    finally:
        panel.close()


def test_the_board_served_over_usbip_streams_through_the_usbip_transport(board):
    from latpanel.stream.transport_usbip import open_usbip
    from latpanel.usbip.server import UsbipServer

    with UsbipServer([board.usb_device()], host="127.0.0.1", port=0) as server:
        t = open_usbip(f"usbip://127.0.0.1:{server.port}/1-1?interface=cdc")
        try:
            assert t.kind == "cdc"
            t.write(b"\x00" + wire(Hello(host_version=1), 3))
            decoder, info = StreamDecoder(1100), None
            deadline = time.monotonic() + 120  # a bound for a stuck run, not a measurement
            while info is None and time.monotonic() < deadline:
                for e in decoder.feed(t.read(0.05)):
                    if isinstance(e, Packet) and isinstance(decode_packet(e), Info):
                        info = decode_packet(e)
            assert info is not None and info.board_id == BOARD_STM32F4 and info.acked_seq == 3
        finally:
            t.close()
    assert board.chip.otg_fs.address == 2  # the server's devnum (SET_ADDRESS at the import)
