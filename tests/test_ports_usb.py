"""`latpanel ports` and latpanel USB panels: the CDC tty, the vendor bulk interface and the HID
interface of one composite device grouped by serial number, probed once, and every way the listing
can fail said in one line. No USB device exists here: the third-party APIs are faked at their
documented boundary (pyserial's `list_ports.comports` returning real `ListPortInfo`s, pyusb's
`usb.core.find` returning objects with the attributes pyusb documents, hidapi's `hid.enumerate`
returning its documented dicts), and the probes that answer go to the simulator (a CDC port whose
device is a sim:// URL, a bulk port over the simulator's link)."""
from __future__ import annotations

import json
import re
import sys

import pytest
import usb.core
import usb.util
from serial.tools import list_ports
from serial.tools.list_ports_common import ListPortInfo

from latpanel.cli import main
from latpanel.layout.load import load_layout
from latpanel.resources import data_path
from latpanel.sim.link import LinkConfig
from latpanel.sim.runner import SimRunner
from latpanel.stream import discovery, transport
from latpanel.stream.transport import BulkTransport, PortUnavailable, SimBulkDevice

HEX256 = data_path("hw_layouts", "hex256.json")
LAYOUT_ID = load_layout(str(HEX256)).layout_id
SERIAL_A = "0123456789ABCDEF01234567"  # 24 hex digits: the chip's 96-bit UID (lp_usb_desc.c)
SERIAL_B = "FEDCBA9876543210FEDCBA98"
PRODUCT = f"latpanel hex256 {LAYOUT_ID}"  # "latpanel <layout name> <layout id>" (lp_usb.h)
# What the firmware documents (firmware/README.md): pid.codes' VID with the placeholder PID.
VID, PID = 0x1209, 0x4C50
NO_LANGID = "The device has no langid (permission issue, no string descriptors supported or device error)"


# ---- fakes at the libraries' boundaries

def cdc_port(device: str, serial: str, vid: int = VID, pid: int = PID) -> ListPortInfo:
    """What pyserial's Linux list_ports makes of a CDC-ACM function (sysfs: vid, pid, serial,
    product and interface strings)."""
    p = ListPortInfo(device, skip_link_detection=True)
    p.vid, p.pid, p.serial_number = vid, pid, serial
    p.manufacturer, p.product, p.interface = "latpanel", PRODUCT, "latpanel stream (CDC)"
    p.location = "1-2:1.0"
    p.apply_usb_info()
    return p


class FakeInterface:
    def __init__(self, number: int, cls: int) -> None:
        self.bInterfaceNumber, self.bInterfaceClass, self.bAlternateSetting = number, cls, 0


class FakeConfiguration:
    def __init__(self, classes) -> None:
        self.bConfigurationValue = 1
        self.interfaces = [FakeInterface(n, c) for n, c in enumerate(classes)]

    def __iter__(self):
        return iter(self.interfaces)


class FakeUsbDevice:
    """pyusb's usb.core.Device as far as discovery reads it: the device descriptor's fields, bus
    and port_numbers, the serial_number and product properties (which read string descriptors and
    raise ValueError without permission, as pyusb's get_string does), and iteration over the
    configurations' interfaces. Interfaces: CDC comm 02, CDC data 0A, vendor FF, HID 03."""

    def __init__(self, serial: str, classes=(0x02, 0x0A, 0xFF, 0x03), port_numbers=(2,), denied: bool = False):
        self.idVendor, self.idProduct, self.bcdDevice = VID, PID, 0x0010
        self.iManufacturer, self.iProduct, self.iSerialNumber = 1, 2, 3
        self.bus, self.address, self.port_numbers = 1, 7, port_numbers
        self._serial, self._denied = serial, denied
        self.configurations = [FakeConfiguration(classes)]

    @property
    def serial_number(self):
        if self._denied:
            raise ValueError(NO_LANGID)
        return self._serial

    @property
    def product(self):
        if self._denied:
            raise ValueError(NO_LANGID)
        return PRODUCT

    def __iter__(self):
        return iter(self.configurations)


def hid_entry(serial: str, path: bytes = b"/dev/hidraw3", vid: int = VID, pid: int = PID,
              usage_page: int = 0xFF00, interface: int = 3, product: str = PRODUCT) -> dict:
    """One dict of hidapi's enumerate, with its documented keys."""
    return {"path": path, "vendor_id": vid, "product_id": pid, "serial_number": serial, "release_number": 0x0010,
            "manufacturer_string": "latpanel", "product_string": product, "usage_page": usage_page, "usage": 1,
            "interface_number": interface, "bus_type": 1}


KEYBOARD = hid_entry("", path=b"/dev/hidraw0", vid=0x046D, pid=0xC31C, usage_page=0x01, interface=0,
                     product="USB Keyboard")


@pytest.fixture
def usb_world(monkeypatch):
    """Sets what the three libraries see; records every port a probe opens. Only the fakes'
    ports exist (no simulator ptys, no real serial, HID or USB devices)."""
    import hid

    world = {"comports": [], "usb": [], "hid": [], "opened": [], "open": {}}

    def find(find_all=False, backend=None, custom_match=None, **match):
        found = [d for d in world["usb"] if all(getattr(d, k) == v for k, v in match.items())]
        return iter(found) if find_all else (found[0] if found else None)

    real_open = transport.open_transport

    def open_transport(port, baud=2_000_000):
        world["opened"].append(port)
        if port in world["open"]:
            return world["open"][port]()
        if port.startswith("sim://"):
            return real_open(port, baud)
        raise PortUnavailable(f"cannot open {port}: no such device (test)")

    monkeypatch.setattr(list_ports, "comports", lambda include_links=False: list(world["comports"]))
    monkeypatch.setattr(usb.core, "find", find)
    monkeypatch.setattr(hid, "enumerate", lambda vendor_id=0, product_id=0: [dict(d) for d in world["hid"]])
    monkeypatch.setattr(discovery, "sim_ptys", lambda: [])
    monkeypatch.setattr(discovery, "sim_usbip_devices", lambda: [])
    monkeypatch.setattr(transport, "open_transport", open_transport)
    return world


def ports_json(capsys, *extra) -> tuple[list[dict], str]:
    assert main(["ports", "--json", "--timeout", "0.3", *extra]) == 0
    out = capsys.readouterr()
    return json.loads(out.out), out.err


def ports_text(capsys) -> tuple[list[str], str]:
    assert main(["ports", "--timeout", "0.3"]) == 0
    out = capsys.readouterr()
    return out.out.splitlines(), out.err


# ---- the tests

def test_the_ids_are_the_firmwares_and_the_udev_rule_names_them():
    assert discovery.usb_ids() == (VID, PID)
    assert 'ATTRS{idVendor}=="1209", ATTRS{idProduct}=="4c50"' in discovery.udev_rule()


def test_one_panel_is_one_group_of_three_ports_probed_once(usb_world, capsys):
    usb_world["comports"] = [cdc_port("sim://hex256", SERIAL_A)]
    usb_world["usb"] = [FakeUsbDevice(SERIAL_A)]
    usb_world["hid"] = [KEYBOARD, hid_entry(SERIAL_A)]
    ports, err = ports_json(capsys)
    assert err == ""
    mine = [p for p in ports if p["device"] == f"1209:4c50:{SERIAL_A}"]
    assert [(p["kind"], p["port"]) for p in mine] == [
        ("usb-cdc", "sim://hex256"), ("usb-bulk", f"usb:1209:4c50:{SERIAL_A}"),
        ("usb-hid", f"hid:1209:4c50:{SERIAL_A}")]
    assert ports.index(mine[0]) + 1 == ports.index(mine[1]) and ports.index(mine[1]) + 1 == ports.index(mine[2])
    assert all(p["serial"] == SERIAL_A and (p["vid"], p["pid"]) == ("1209", "4c50") for p in mine)
    # one HELLO for the device, through its CDC function; its answer is on that entry only
    assert usb_world["opened"] == ["sim://hex256"]
    assert (mine[0]["layout_id"], mine[0]["board"], mine[0]["cells"]) == (LAYOUT_ID, "host port (simulator)", 256)
    assert [p["layout_id"] for p in mine[1:]] == [None, None]
    keyboard = next(p for p in ports if p["port"] == "hid:path=/dev/hidraw0")
    assert keyboard["kind"] == "hid" and keyboard["device"] is None  # listed, never written to
    # --port auto sees the panel once
    assert discovery.pick(LAYOUT_ID, ports=ports) == "sim://hex256"
    assert discovery.pick_any(ports=ports) == "sim://hex256"


def test_the_table_shows_the_panel_then_its_three_ports(usb_world, capsys):
    usb_world["comports"] = [cdc_port("sim://hex256", SERIAL_A)]
    usb_world["usb"] = [FakeUsbDevice(SERIAL_A)]
    usb_world["hid"] = [KEYBOARD, hid_entry(SERIAL_A)]
    lines, err = ports_text(capsys)
    assert err == ""
    header = lines[0]
    assert header.split()[:4] == ["PORT", "KIND", "VID:PID", "SERIAL"]
    k = next(i for i, line in enumerate(lines) if line.startswith("USB panel"))
    assert lines[k] == (f"USB panel 1209:4c50 serial {SERIAL_A} ({PRODUCT}): host port (simulator), layout "
                        f"{LAYOUT_ID}, 256 cells (answered on sim://hex256)")
    rows = lines[k + 1:k + 4]
    assert [r.split()[:4] for r in rows] == [
        ["sim://hex256", "usb-cdc", "1209:4c50", SERIAL_A],
        [f"usb:1209:4c50:{SERIAL_A}", "usb-bulk", "1209:4c50", SERIAL_A],
        [f"hid:1209:4c50:{SERIAL_A}", "usb-hid", "1209:4c50", SERIAL_A]]
    assert all(r.startswith("  ") for r in rows)
    assert rows[0].endswith("CDC-ACM: answered")
    for r in rows + [next(line for line in lines if "hidraw0" in line)]:  # the columns line up under their names
        starts = [m.start() for m in re.finditer(r"\S+", r)]
        assert starts[1:4] == [header.index("KIND"), header.index("VID:PID"), header.index("SERIAL")], r


def test_two_panels_are_told_apart_by_serial_and_a_panel_without_cdc_is_probed_over_bulk(usb_world, capsys):
    runner = SimRunner(str(HEX256), LinkConfig(baud=4_000_000)).start()
    try:
        bulk = SimBulkDevice(runner)
        usb_world["open"][f"usb:1209:4c50:{SERIAL_B}"] = lambda: BulkTransport(bulk.ep_out, bulk.ep_in, "usb:sim")
        usb_world["comports"] = [cdc_port("sim://hex256", SERIAL_A)]
        usb_world["usb"] = [FakeUsbDevice(SERIAL_A), FakeUsbDevice(SERIAL_B, port_numbers=(3,))]
        usb_world["hid"] = [hid_entry(SERIAL_A), hid_entry(SERIAL_B, path=b"/dev/hidraw4")]
        ports, _ = ports_json(capsys)
    finally:
        runner.close()
    groups = {}
    for p in ports:
        groups.setdefault(p["device"], []).append(p["kind"])
    assert groups == {f"1209:4c50:{SERIAL_A}": ["usb-cdc", "usb-bulk", "usb-hid"],
                      f"1209:4c50:{SERIAL_B}": ["usb-bulk", "usb-hid"]}
    assert sorted(usb_world["opened"]) == sorted(["sim://hex256", f"usb:1209:4c50:{SERIAL_B}"])
    answered = {p["port"]: p["layout_id"] for p in ports if p["layout_id"]}
    assert answered == {"sim://hex256": LAYOUT_ID, f"usb:1209:4c50:{SERIAL_B}": LAYOUT_ID}
    # two panels of one layout: --port auto asks for a choice, naming one port of each
    from latpanel.errors import UserError
    with pytest.raises(UserError, match="2 panels"):
        discovery.pick(LAYOUT_ID, ports=ports)


def test_open_bulk_selects_the_device_by_its_serial(monkeypatch):
    """usb:VID:PID:SERIAL (the port `latpanel ports` lists) opens that panel, not the first one."""

    class Endpoint:
        def __init__(self, address):
            self.bEndpointAddress, self.bmAttributes, self.wMaxPacketSize = address, 0x02, 64

    class Interface(FakeInterface):
        def __init__(self, number, cls):
            super().__init__(number, cls)
            self.endpoints = [Endpoint(0x03), Endpoint(0x83)] if cls == 0xFF else []

        def __iter__(self):
            return iter(self.endpoints)

    class Device(FakeUsbDevice):
        def __init__(self, serial):
            super().__init__(serial)
            self.configurations[0].interfaces = [Interface(n, c) for n, c in enumerate((0x02, 0x0A, 0xFF, 0x03))]

        def get_active_configuration(self):
            return self.configurations[0]

        def is_kernel_driver_active(self, number):
            return False

    devices = [Device(SERIAL_A), Device(SERIAL_B)]
    claimed = []
    monkeypatch.setattr(usb.core, "find", lambda find_all=False, **match: iter(devices))
    monkeypatch.setattr(usb.util, "get_string", lambda dev, index, langid=None: dev._serial)
    monkeypatch.setattr(usb.util, "claim_interface", lambda dev, number: claimed.append((dev._serial, number)))
    monkeypatch.setattr(usb.util, "dispose_resources", lambda dev: None)
    t = transport.open_bulk(f"usb:1209:4c50:{SERIAL_B}")
    assert claimed == [(SERIAL_B, 2)] and t.ep_out.bEndpointAddress == 0x03 and t.ep_in.bEndpointAddress == 0x83


def test_a_panel_that_does_not_answer_is_listed_with_why(usb_world, capsys):
    class Silent(transport.Transport):
        name, kind = f"usb:1209:4c50:{SERIAL_A}", "bulk"

        def write(self, data):
            pass

        def read(self, timeout):
            return b""

    usb_world["comports"] = [cdc_port("/dev/ttyACM7", SERIAL_A)]  # does not open (busy, gone)
    usb_world["usb"] = [FakeUsbDevice(SERIAL_A)]
    usb_world["hid"] = [hid_entry(SERIAL_A, path=b"/nonexistent/hidraw3")]
    usb_world["open"][f"usb:1209:4c50:{SERIAL_A}"] = Silent
    ports, err = ports_json(capsys)
    assert err == ""
    cdc, bulk, hid_port = ports
    # the tty did not open: the next interface was tried; bulk opened and did not answer: HID was not tried
    assert usb_world["opened"] == ["/dev/ttyACM7", f"usb:1209:4c50:{SERIAL_A}"]
    assert "cannot open /dev/ttyACM7" in cdc["error"]
    assert bulk["error"].startswith(f"no answer from usb:1209:4c50:{SERIAL_A} within 0.3 s")
    assert hid_port["error"] is None and all(p["layout_id"] is None for p in ports)
    assert main(["ports", "--timeout", "0.3"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert any(line.startswith(f"USB panel 1209:4c50 serial {SERIAL_A}") and
               f": no answer from usb:1209:4c50:{SERIAL_A} within 0.3 s" in line for line in lines), lines
    assert lines[-2].strip().split()[0] == f"usb:1209:4c50:{SERIAL_A}" and "vendor bulk: no answer" in lines[-2]


def test_permission_denied_is_one_note_with_the_udev_rule(usb_world, capsys, monkeypatch, tmp_path):
    """pyusb cannot read the serial without permission (ValueError: no langid): the serial comes
    from sysfs, the bulk port is listed but not probed; the tty refuses with EACCES; one note line
    with the rule for 1209:4c50, no traceback, exit 0."""
    (tmp_path / "1-2").mkdir()
    (tmp_path / "1-2" / "serial").write_text(SERIAL_A + "\n")
    monkeypatch.setattr(discovery, "SYSFS_USB", str(tmp_path))

    def denied():
        try:
            raise PermissionError(13, "Permission denied", "/dev/ttyACM0")
        except OSError as exc:
            raise PortUnavailable(f"cannot open /dev/ttyACM0: {exc}") from None

    usb_world["comports"] = [cdc_port("/dev/ttyACM0", SERIAL_A)]
    usb_world["usb"] = [FakeUsbDevice(SERIAL_A, denied=True)]
    usb_world["open"]["/dev/ttyACM0"] = denied
    ports, err = ports_json(capsys)
    assert [(p["kind"], p["serial"], p["error"]) for p in ports] == [
        ("usb-cdc", SERIAL_A, "permission denied"), ("usb-bulk", SERIAL_A, "permission denied")]
    assert ports[1]["port"] == f"usb:1209:4c50:{SERIAL_A}"
    assert usb_world["opened"] == ["/dev/ttyACM0"]  # the bulk interface is not opened without permission
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("latpanel: note: no permission"), err
    assert 'SUBSYSTEMS=="usb", ATTRS{idVendor}=="1209", ATTRS{idProduct}=="4c50"' in lines[0]
    assert "Traceback" not in err


def test_no_libusb_is_one_line_and_the_rest_is_still_listed(usb_world, capsys, monkeypatch):
    def no_backend(**_):
        raise usb.core.NoBackendError("No backend available")

    monkeypatch.setattr(usb.core, "find", no_backend)
    usb_world["comports"] = [cdc_port("sim://hex256", SERIAL_A)]
    usb_world["hid"] = [hid_entry(SERIAL_A)]
    ports, err = ports_json(capsys)
    assert err.splitlines() == ["latpanel: note: no libusb backend: USB bulk interfaces are not listed "
                                "(install libusb-1.0, e.g. apt install libusb-1.0-0)"]
    assert [p["kind"] for p in ports] == ["usb-cdc", "usb-hid"] and ports[0]["layout_id"] == LAYOUT_ID
    lines, err = ports_text(capsys)
    assert len(err.splitlines()) == 1 and any(line.startswith("USB panel") for line in lines)


def test_no_hidapi_is_one_line(usb_world, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "hid", None)  # import hid: ImportError, as without the package
    usb_world["usb"] = [FakeUsbDevice(SERIAL_A)]
    usb_world["open"][f"usb:1209:4c50:{SERIAL_A}"] = lambda: (_ for _ in ()).throw(
        PortUnavailable(f"cannot open usb:1209:4c50:{SERIAL_A}: [Errno 16] Resource busy"))
    ports, err = ports_json(capsys)
    assert len(err.splitlines()) == 1 and re.match(r"latpanel: note: hidapi is missing \(.*\): HID devices are not "
                                                    r"listed \(pip install hidapi\)$", err.strip()), err
    assert [(p["kind"], p["error"]) for p in ports] == [
        ("usb-bulk", f"cannot open usb:1209:4c50:{SERIAL_A}: [Errno 16] Resource busy")]


def test_only_vendor_defined_hid_is_probed_and_a_build_without_bulk_lists_no_bulk_port(usb_world, capsys):
    """A panel built with CDC + HID only (the STM32F405/407's OTG_FS: -DLP_USB_WITH_VENDOR=0) has no
    vendor interface: no usb: port for it. A HID interface of the panel's VID:PID on a non-vendor
    usage page, and a keyboard, are listed and never opened."""
    usb_world["usb"] = [FakeUsbDevice(SERIAL_A, classes=(0x02, 0x0A, 0x03))]
    usb_world["hid"] = [KEYBOARD, hid_entry(SERIAL_A, usage_page=0x0C, path=b"/dev/hidraw5"),
                        hid_entry(SERIAL_A, path=b"/nonexistent/hidraw6")]
    ports, _ = ports_json(capsys)
    assert [(p["kind"], p["port"]) for p in ports] == [
        ("hid", "hid:path=/dev/hidraw0"), ("hid", "hid:path=/dev/hidraw5"), ("usb-hid", f"hid:1209:4c50:{SERIAL_A}")]
    assert usb_world["opened"] == [f"hid:1209:4c50:{SERIAL_A}"]
