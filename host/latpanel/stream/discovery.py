"""Finding panels: serial ports (pyserial's list_ports), the ptys of running `latpanel sim`
processes, HID devices (hidapi's enumerate), latpanel USB devices' vendor bulk interfaces (pyusb),
USB/IP servers' devices (those given, and those of running `latpanel sim --usbip` processes), each
probed with HELLO for a short time.

Only vendor-defined HID devices (usage page 0xFF00 and above) are probed: keyboards and mice are
listed but never written to. A simulator's pty is found through /proc (a `latpanel sim` process of
this user holding /dev/pts/N open beyond its standard streams), so other terminals are never probed.

A latpanel USB panel (the firmware's VID:PID, `usb_ids()`, read from firmware/src/usb/lp_usb_config.h)
shows up as up to three ports, one per function of its composite device: its CDC-ACM tty
("usb-cdc"), its vendor bulk interface ("usb-bulk", `usb:VID:PID:SERIAL`) and its HID interface
("usb-hid", `hid:VID:PID:SERIAL`). They share "device" (VID:PID:SERIAL, the chip UID's 24 hex
digits) and are probed once per device, through the first of CDC, bulk, HID that opens; the probe's
board, layout id, cells and mode are on the entry that answered (so --port auto counts a panel once),
and "error" says why an interface was not reached. What stopped the listing itself (no hidapi, no
libusb, no permission) comes back as notes, one line each (`discover(notes=...)`).
"""
from __future__ import annotations

import errno
import functools
import os
import re
from concurrent.futures import ThreadPoolExecutor

from ..errors import RuntimeFailure, UserError
from ..protocol.constants import BOARD_NAMES, InfoFlag
from ..resources import data_path

PROBE_TIMEOUT = 0.5
USB_CONFIG_H = ("firmware", "src", "usb", "lp_usb_config.h")  # where LP_USB_VID / LP_USB_PID are defined
SYSFS_USB = "/sys/bus/usb/devices"  # Linux: a device's serial and product, readable without opening it
VENDOR_CLASS = 0xFF  # bInterfaceClass of the vendor bulk interface (USB class codes)
HID_VENDOR_PAGE = 0xFF00  # HUT: the vendor-defined usage pages are 0xFF00..0xFFFF
PROBE_ORDER = ("cdc", "bulk", "hid")  # a USB panel is probed through the first of these that opens


@functools.lru_cache(maxsize=None)
def usb_ids() -> tuple[int, int] | None:
    """(VID, PID) of a latpanel USB device: the defaults of LP_USB_VID and LP_USB_PID in the
    firmware's lp_usb_config.h, the one place they are written (shipped with the package). None when
    the header cannot be read: then no USB device is recognised as a panel."""
    try:
        text = data_path(*USB_CONFIG_H).read_text(encoding="utf-8")
    except OSError:
        return None
    found = dict(re.findall(r"^#define\s+LP_USB_(VID|PID)\s+0x([0-9A-Fa-f]{1,4})[uU]?\s*$", text, re.M))
    if set(found) != {"VID", "PID"}:
        return None
    return int(found["VID"], 16), int(found["PID"], 16)


def udev_rule() -> str:
    """The one udev rule that gives the logged-in user (and the plugdev group) a latpanel USB
    device: its USB node, its tty and its hidraw node (SUBSYSTEMS matches them all through their
    USB parent)."""
    vid, pid = usb_ids() or (0, 0)
    return (f'SUBSYSTEMS=="usb", ATTRS{{idVendor}}=="{vid:04x}", ATTRS{{idProduct}}=="{pid:04x}", '
            f'MODE="0660", GROUP="plugdev", TAG+="uaccess"')


def permission_hint() -> str:
    return (f"no permission to open a latpanel USB device: put the line '{udev_rule()}' in "
            "/etc/udev/rules.d/70-latpanel.rules, run sudo udevadm control --reload && sudo udevadm trigger, "
            "and replug the panel")


def _note(text: str) -> dict:
    """A line about the listing itself, carried in a port list and taken out by discover()."""
    return {"kind": "note", "note": text}


def _is_panel(vid, pid) -> bool:
    ids = usb_ids()
    return ids is not None and vid is not None and pid is not None and (int(vid), int(pid)) == ids


def _device_key(vid: int, pid: int, serial: str | None) -> str | None:
    """What the interfaces of one physical device share: VID:PID:SERIAL (None without a serial)."""
    return f"{vid:04x}:{pid:04x}:{serial}" if serial else None


def serial_ports() -> list[dict]:
    from serial.tools import list_ports

    out = []
    for p in list_ports.comports():
        entry = {"kind": "serial", "port": p.device, "vid": _hex(p.vid), "pid": _hex(p.pid),
                 "serial": p.serial_number, "description": p.description if p.description != "n/a" else None}
        if _is_panel(p.vid, p.pid):  # a latpanel's CDC-ACM function
            entry.update(kind="usb-cdc", interface="cdc", device=_device_key(p.vid, p.pid, p.serial_number),
                         description=p.product or entry["description"])
        out.append(entry)
    return out


def sim_processes():
    """(pid, argv, [(fd, what it points at)]) of each running `latpanel sim` process of this user,
    in pid order: the /proc scan that finds simulators' ptys here and their USB/IP servers'
    sockets (sim_usbip.py). A process that ends while it is read is left out."""
    me = os.getuid()
    for pid in sorted((d for d in os.listdir("/proc") if d.isdigit()), key=int):
        try:
            if os.stat(f"/proc/{pid}").st_uid != me:
                continue
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                argv = [a.decode(errors="replace") for a in f.read().split(b"\0") if a]
            if not _is_sim(argv):
                continue
            fds = [(int(fd), os.readlink(f"/proc/{pid}/fd/{fd}")) for fd in os.listdir(f"/proc/{pid}/fd")]
        except (OSError, ValueError):
            continue
        yield pid, argv, fds


def sim_ptys() -> list[dict]:
    out, seen = [], set()
    for pid, _argv, fds in sim_processes():
        for fd, target in fds:
            if fd >= 3 and re.fullmatch(r"/dev/pts/\d+", target) and target not in seen:
                seen.add(target)
                out.append({"kind": "serial", "port": target, "vid": None, "pid": None, "serial": None,
                            "description": f"latpanel sim (pid {pid})"})
    return out


def _is_sim(argv: list[str]) -> bool:
    for k, a in enumerate(argv):
        if (os.path.basename(a) == "latpanel" or a == "latpanel" or a.endswith("latpanel/__main__.py")) \
                and "sim" in argv[k + 1:k + 2]:
            return True
        if a == "-m" and argv[k + 1:k + 3] == ["latpanel", "sim"]:
            return True
    return False


def hid_devices() -> list[dict]:
    try:
        import hid
    except ImportError as exc:  # the hidapi package, or (pyhidapi) its C library
        return [_note(f"hidapi is missing ({exc}): HID devices are not listed (pip install hidapi)")]
    try:
        devices = hid.enumerate()
    except Exception as exc:  # no hidapi backend: nothing to list
        return [_note(f"HID devices are not listed: hidapi's enumerate failed ({exc})")]
    out = []
    for d in devices:
        path = d.get("path", b"")
        path = path.decode(errors="replace") if isinstance(path, bytes) else str(path)
        vendor = (d.get("usage_page") or 0) >= HID_VENDOR_PAGE
        entry = {"kind": "hid", "port": f"hid:path={path}", "vid": _hex(d.get("vendor_id")),
                 "pid": _hex(d.get("product_id")), "serial": d.get("serial_number") or None,
                 "description": d.get("product_string") or None, "_probe": vendor}
        if vendor and _is_panel(d.get("vendor_id"), d.get("product_id")):  # a latpanel's HID function
            vid, pid, serial = d["vendor_id"], d["product_id"], entry["serial"]
            entry.update(kind="usb-hid", interface="hid", device=_device_key(vid, pid, serial), _path=path)
            if serial and ":" not in serial:  # stable across replugs, unlike the path
                entry["port"] = f"hid:{vid:04x}:{pid:04x}:{serial}"
        out.append(entry)
    return out


def usb_devices() -> list[dict]:
    """The vendor bulk interfaces of latpanel USB devices (pyusb over libusb), as usb:VID:PID:SERIAL
    ports; a device without one (a build without the vendor function) is not listed here. No
    libusb, or no permission to read a device's serial number, is a note (with the udev rule)."""
    ids = usb_ids()
    if ids is None:
        return []
    try:
        import usb.core
    except ImportError as exc:
        return [_note(f"pyusb is missing ({exc}): USB bulk interfaces are not listed (pip install pyusb)")]
    try:
        devices = list(usb.core.find(find_all=True, idVendor=ids[0], idProduct=ids[1]))
    except usb.core.NoBackendError:
        return [_note("no libusb backend: USB bulk interfaces are not listed "
                      "(install libusb-1.0, e.g. apt install libusb-1.0-0)")]
    except (OSError, ValueError) as exc:  # usb.core.USBError is an OSError
        return [_note(f"USB bulk interfaces are not listed: {exc}")]
    out = []
    for dev in devices:
        if not _has_vendor_interface(dev):
            continue
        serial, error = _usb_string(dev, "serial_number", "serial")
        product, _ = _usb_string(dev, "product", "product")
        vid, pid = int(dev.idVendor), int(dev.idProduct)
        port = f"usb:{vid:04x}:{pid:04x}" + (f":{serial}" if serial else "")
        out.append({"kind": "usb-bulk", "port": port, "vid": _hex(vid), "pid": _hex(pid), "serial": serial,
                    "description": product or "USB vendor bulk interface", "interface": "bulk",
                    "device": _device_key(vid, pid, serial), "error": error, "_probe": error is None})
    return out  # discover() adds the udev rule's note for a permission denied


def _has_vendor_interface(dev) -> bool:
    try:
        return any(i.bInterfaceClass == VENDOR_CLASS for cfg in dev for i in cfg)
    except Exception:  # descriptors that cannot be read: let the probe say what is wrong
        return True


def _usb_string(dev, attribute: str, sysfs_name: str) -> tuple[str | None, str | None]:
    """(the string, None), or (what sysfs says, "permission denied ...") when the device cannot be
    opened to read it; (None, None) when it has no such string."""
    try:
        return getattr(dev, attribute) or None, None
    except (OSError, ValueError) as exc:  # USBError; ValueError: "The device has no langid (permission issue, ...)"
        if not (_denied(exc) or "langid" in str(exc)):
            return _sysfs(dev, sysfs_name), f"reading its {attribute.replace('_', ' ')}: {exc}"
        return _sysfs(dev, sysfs_name), "permission denied"


def _sysfs(dev, name: str) -> str | None:
    try:
        where = f"{dev.bus}-{'.'.join(str(n) for n in dev.port_numbers)}"
        with open(os.path.join(SYSFS_USB, where, name), encoding="utf-8") as f:
            return f.read().strip() or None
    except (OSError, TypeError, AttributeError):
        return None


def _denied(exc: BaseException | None) -> bool:
    """True when exc, or what it was raised from or during, is a refused permission."""
    seen = 0
    while exc is not None and seen < 5:
        if getattr(exc, "errno", None) in (errno.EACCES, errno.EPERM):
            return True
        if re.search(r"permission denied|access denied|insufficient permissions", str(exc), re.I):
            return True
        exc = exc.__cause__ or exc.__context__
        seen += 1
    return False


def usbip_devices(servers: tuple = (), quiet: bool = False) -> list[dict]:
    """The devices each USB/IP server ("HOST[:PORT]", usbipd's 3240 by default) exports, as
    usbip:// ports (the transport picks the interface: CDC, else vendor bulk, else HID). A server
    that cannot be reached is listed as such, with no port to probe; with quiet it is left out."""
    from ..address import host_port
    from ..usbip import client, wire

    out = []
    for server in servers:
        try:
            where = host_port(server, wire.USBIP_PORT)
        except ValueError:
            raise UserError(f"--usbip {server}: expected HOST[:PORT]") from None
        try:
            records = client.list_devices(*where, timeout=2.0)
        except (OSError, wire.WireError) as exc:
            if quiet:
                continue
            out.append({"kind": "usbip", "port": f"usbip://{where[0]}:{where[1]}", "vid": None, "pid": None,
                        "serial": None, "description": f"no USB/IP server: {exc}", "_probe": False})
            continue
        for r in records:
            classes = sorted({f"{i.interface_class:02x}" for i in r.interfaces})
            out.append({"kind": "usbip", "port": f"usbip://{where[0]}:{where[1]}/{r.busid}", "vid": _hex(r.id_vendor),
                        "pid": _hex(r.id_product), "serial": None,
                        "description": f"USB/IP {r.busid}, interface classes {' '.join(classes) or 'none'}"})
    return out


def sim_usbip_devices() -> list[dict]:
    """The USB devices that running `latpanel sim --usbip` processes of this user export, found
    without an address (sim_usbip.py); their other listening sockets (a live view) answer no
    OP_REQ_DEVLIST and are left out."""
    from .sim_usbip import sim_usbip_servers

    return usbip_devices(tuple(sim_usbip_servers()), quiet=True)


def _hex(v) -> str | None:
    return None if v is None else f"{int(v):04x}"


def probe(port: str, timeout: float = PROBE_TIMEOUT, baud: int = 2_000_000) -> dict | None:
    """{"board", "board_id", "layout_id", "cells", "mode"} when the device on port answers HELLO in
    time, else None. A device in its bootloader is listed with mode "bootloader" and layout_id
    None (it is no panel to stream to, so --port auto never picks it)."""
    return probe_why(port, timeout, baud)[0]


def probe_why(port: str, timeout: float = PROBE_TIMEOUT, baud: int = 2_000_000) -> tuple:
    """(probe()'s answer or None, why there is none or None, whether the port opened)."""
    from .session import NoAnswer, Session, WrongPanel
    from .transport import PortUnavailable, TransportGone, open_transport

    s = Session(lambda: open_transport(port, baud), hello_timeout=timeout, reconnect=False)
    try:
        info = s.open()
        mode = "application"
    except WrongPanel as exc:
        if exc.info is None or not exc.info.flags & InfoFlag.IN_BOOTLOADER:
            return None, str(exc), True
        info, mode = exc.info, "bootloader"
    except (NoAnswer, TransportGone) as exc:
        return None, str(exc), True
    except (PortUnavailable, OSError) as exc:
        return None, "permission denied" if _denied(exc) else str(exc), False
    finally:
        s._drop_transport()
    board = BOARD_NAMES.get(info.board_id, f"unknown ({info.board_id})")
    if mode == "bootloader":
        return {"board": board, "board_id": info.board_id, "layout_id": None, "cells": None, "mode": mode}, None, True
    return ({"board": board, "board_id": info.board_id, "layout_id": f"{info.layout_id:08x}",
             "cells": info.cells_per_module * info.module_count, "mode": mode}, None, True)


def _probe_device(entries: list[dict], timeout: float, baud: int) -> None:
    """One probe for the entries of one device: through each in turn until one opens (a port
    that opened and did not answer is the device's answer: its other interfaces are not tried).
    The answer goes on the entry that answered, each failure on its entry's "error". A port of
    no USB device is probed by probe() alone (what the tests of --port auto replace)."""
    if len(entries) == 1 and entries[0]["device"] is None and not entries[0].get("interface"):
        answer = probe(entries[0]["port"], timeout, baud)
        if answer:
            entries[0].update(answer)
        return
    for p in entries:
        if p["error"]:
            continue
        path = p.get("_path", "")
        if path.startswith("/dev/") and os.path.exists(path) and not os.access(path, os.R_OK | os.W_OK):
            p["error"] = "permission denied"  # hidapi says only "open failed"
            continue
        answer, why, opened = probe_why(p["port"], timeout, baud)
        if answer:
            p.update(answer)
            return
        p["error"] = why
        if opened:
            return


def discover(timeout: float = PROBE_TIMEOUT, extra: tuple = (), baud: int = 2_000_000,
             usbip: tuple = (), notes: list | None = None) -> list[dict]:
    """Every port there is (serial ports, `latpanel sim` ptys, HID devices, latpanel USB devices'
    bulk interfaces, the devices of the USB/IP servers in `usbip`, and `extra`), each probed with
    HELLO at once (a USB panel once, whichever of its interfaces there are): its dict with the
    probe's board, layout id, cells and mode (None for a port where nothing answered), "device"
    (VID:PID:SERIAL of a latpanel USB device, shared by its interfaces, which come one after
    another) and "error" (why it did not answer, when that is known). Lines about the listing
    (no hidapi, no libusb, no permission: each once) are appended to notes. The one probe loop of
    every command's --port auto."""
    found = serial_ports() + sim_ptys() + hid_devices() + usb_devices() + usbip_devices(usbip)
    given = {p["port"] for p in found if "port" in p}
    found += [p for p in sim_usbip_devices() if p["port"] not in given]
    said = list(dict.fromkeys(p["note"] for p in found if p.get("kind") == "note"))
    ports = [p for p in found if p.get("kind") != "note"]
    known = {p["port"] for p in ports}
    ports += [{"kind": "serial", "port": e, "vid": None, "pid": None, "serial": None, "description": "given"}
              for e in extra if e not in known]
    for p in ports:
        p.update({"board": None, "board_id": None, "layout_id": None, "cells": None, "mode": None})
        p.setdefault("device", None)
        p.setdefault("error", None)
    ports = _grouped(ports)
    jobs, devices = [], {}  # one job per port, or per USB device (its interfaces in PROBE_ORDER)
    for p in ports:
        if not p.pop("_probe", True):
            continue
        if p["device"] is None:
            jobs.append([p])
        elif p["device"] not in devices:
            devices[p["device"]] = [p]
            jobs.append(devices[p["device"]])
        else:
            devices[p["device"]].append(p)
    if jobs:
        with ThreadPoolExecutor(max_workers=max(1, min(16, len(jobs)))) as pool:
            list(pool.map(lambda job: _probe_device(job, timeout, baud), jobs))
    for p in ports:
        p.pop("_path", None)
    hint = permission_hint()
    if hint not in said and any(p["error"] == "permission denied" and p.get("kind", "").startswith("usb-")
                                   for p in ports):
        said.append(hint)
    if notes is not None:
        notes += said
    return ports


def _grouped(ports: list[dict]) -> list[dict]:
    """The ports in their order, but the interfaces of one USB device together (CDC, bulk, HID)
    where the first of them was."""
    order: dict = {}
    for k, p in enumerate(ports):
        order.setdefault(p["device"] if p["device"] is not None else k, []).append(p)
    rank = {name: k for k, name in enumerate(PROBE_ORDER)}
    return [p for group in order.values() for p in sorted(group, key=lambda p: rank.get(p.get("interface"), 0))]


def pick(layout_id: str, timeout: float = PROBE_TIMEOUT, ports: list[dict] | None = None) -> str:
    """The one port whose panel has this layout id. None found is a RuntimeFailure (no such panel is
    there: exit 1, like a port that cannot be opened); several a UserError (choose one: exit 2)."""
    ports = discover(timeout) if ports is None else ports
    match = [p["port"] for p in ports if p.get("layout_id") == layout_id]
    if len(match) == 1:
        return match[0]
    if not match:
        others = [f"{p['port']} ({p['layout_id']})" for p in ports if p.get("layout_id")]
        seen = f"; panels seen: {', '.join(others)}" if others else ""
        raise RuntimeFailure(f"--port auto: no panel with layout id {layout_id} answered{seen}")
    raise UserError(f"--port auto: {len(match)} panels have layout id {layout_id} ({', '.join(match)}); "
                    f"choose one with --port")


def pick_any(timeout: float = PROBE_TIMEOUT, ports: list[dict] | None = None) -> str:
    """--port auto for commands that take any device (latpanel info): the one port whose device
    answered, panel or bootloader; RuntimeFailure for none, UserError for several (as pick)."""
    ports = discover(timeout) if ports is None else ports
    match = [p for p in ports if p.get("board_id") is not None]
    if len(match) == 1:
        return match[0]["port"]
    if not match:
        raise RuntimeFailure("--port auto: no device answered (latpanel ports lists what there is)")
    raise UserError(f"--port auto: {len(match)} devices answered ({', '.join(p['port'] for p in match)}); "
                    f"choose one with --port")
