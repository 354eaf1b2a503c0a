"""A USB/IP server (the "usb host" side of usbip_protocol.rst, section "Architecture") exporting one or
more devices, each behind a backend.UsbDeviceBackend.

    server = UsbipServer([backend], host="127.0.0.1", port=0).start()   # port 0: a free port
    server.port                                                        # the one it got
    ...
    server.close()

Busids are "1-1", "1-2", … in the order given (or the keys of a dict), busnum 1, devnum 2, 3, …
(address 1 being the root hub's on Linux); the path field is "/latpanel/usb1/1-1" (there is no sysfs
behind it). A connection's first packet decides what it is:
- OP_REQ_DEVLIST: OP_REP_DEVLIST with every device's record, filled from its descriptors (idVendor,
  idProduct, bcdDevice, the class triple and bNumConfigurations from the device descriptor;
  bConfigurationValue and bNumInterfaces from the configuration descriptor, and an interface record
  per interface from its first alternate setting), then the connection is closed.
- OP_REQ_IMPORT: for a busid that exists and nobody holds, the device is bus-reset and given its
  address (SET_ADDRESS devnum through control(), as the host it hangs on would have done: a Linux
  usbipd exports enumerated devices), OP_REP_IMPORT OK with its record, and the connection carries
  its URBs (scheduler.py) until the client closes it. Otherwise OP_REP_IMPORT with status 1.
  bConfigurationValue in the records is the configuration's value (what an exported, configured
  device shows); the importer still sends SET_CONFIGURATION, which goes to the backend.

**Threads, not asyncio**, because the backends are synchronous and not reentrant (the firmware's C
core through ctypes: a call may take a while and must never overlap another), and because the
server runs inside synchronous programs (`latpanel sim`, tests) that have no event loop to lend.
Per connection: a reader (this module: decodes commands, queues them), a writer (sends replies in
order from a queue, so no lock is held across a socket send) and, for an import, the device's URB
scheduler thread with its 1 ms frame clock. Every backend call is made under the device's lock.
"""
from __future__ import annotations

import logging
import queue
import select
import socket
import threading
from collections.abc import Callable, Mapping, Sequence

from . import wire
from .backend import UsbDeviceBackend
from .descriptors import SET_ADDRESS, Configuration, DeviceDescriptor, setup_packet
from .pacing import FullSpeedPacing
from .scheduler import UrbScheduler

log = logging.getLogger(__name__)

OP_TIMEOUT_S = 10.0  # a connection that sends no complete OP request within this is dropped


class ExportedDevice:
    def __init__(self, backend: UsbDeviceBackend, busid: str, busnum: int, devnum: int, path: str) -> None:
        self.backend, self.busid, self.busnum, self.devnum, self.path = backend, busid, busnum, devnum, path
        self.lock = threading.RLock()
        self.session: _Session | _Reserved | None = None
        self.imports = 0

    def descriptors(self) -> tuple[DeviceDescriptor, Configuration, int]:
        with self.lock:
            dev = DeviceDescriptor.parse(bytes(self.backend.device_descriptor()))
            config = Configuration.parse(bytes(self.backend.configuration_descriptor()))
            speed = int(self.backend.speed())
        return dev, config, speed

    def record(self) -> wire.DeviceRecord:
        dev, config, speed = self.descriptors()
        interfaces = tuple(wire.InterfaceRecord(i.interface_class, i.interface_subclass, i.interface_protocol)
                           for i in config.defaults())
        return wire.DeviceRecord(
            path=self.path, busid=self.busid, busnum=self.busnum, devnum=self.devnum, speed=speed,
            id_vendor=dev.id_vendor, id_product=dev.id_product, bcd_device=dev.bcd_device,
            device_class=dev.device_class, device_subclass=dev.device_subclass,
            device_protocol=dev.device_protocol, configuration_value=config.value,
            num_configurations=dev.num_configurations, num_interfaces=len(interfaces), interfaces=interfaces)


class _Session:
    """An imported device's connection: reader (the caller's thread), writer, URB scheduler."""

    def __init__(self, sock: socket.socket, device: ExportedDevice, config: Configuration,
                 pacing: FullSpeedPacing) -> None:
        self.sock, self.device = sock, device
        self._out: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self.scheduler = UrbScheduler(device.backend, device.lock, config, pacing, self._out.put,
                                      name=f"usbip-{device.busid}", on_gone=self.kill)
        self._writer = threading.Thread(target=self._write_loop, name=f"usbip-{device.busid}-tx", daemon=True)

    def run(self) -> None:
        self._writer.start()
        self.scheduler.start()
        read = lambda n: wire.recv_exact(self.sock, n)  # noqa: E731
        try:
            while True:
                cmd = wire.recv_command(read)
                if isinstance(cmd, wire.CmdSubmit):
                    self.scheduler.submit(cmd)
                else:
                    self.scheduler.unlink(cmd)
        except wire.WireError as exc:
            log.warning("usbip %s: %s; closing the connection", self.device.busid, exc)
        except (EOFError, OSError):
            pass
        finally:
            self.scheduler.stop()
            self._out.put(None)
            self._writer.join()
            _close(self.sock)

    def _write_loop(self) -> None:
        while True:
            item = self._out.get()
            if item is None:
                return
            chunks = [item]
            while True:  # coalesce what is already queued into one send
                try:
                    more = self._out.get_nowait()
                except queue.Empty:
                    break
                if more is None:
                    self._send(chunks)
                    return
                chunks.append(more)
            if not self._send(chunks):
                while self._out.get() is not None:  # drain until the reader ends the session
                    pass
                return

    def _send(self, chunks: list[bytes]) -> bool:
        try:
            self.sock.sendall(b"".join(chunks))
            return True
        except OSError:
            try:
                self.sock.shutdown(socket.SHUT_RDWR)  # the reader sees it and ends the session
            except OSError:
                pass
            return False

    def kill(self) -> None:
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass


class _Reserved:
    """A device's session slot while an import sets the device up."""

    def kill(self) -> None:
        pass


def _peer(sock: socket.socket) -> str:
    try:
        host, port = sock.getpeername()[:2]
        return f"{host}:{port}"
    except OSError:
        return "?"


def _close(sock: socket.socket) -> None:
    try:
        sock.close()
    except OSError:
        pass


class UsbipServer:
    def __init__(self, devices: Sequence[UsbDeviceBackend] | Mapping[str, UsbDeviceBackend],
                 host: str = "127.0.0.1", port: int = wire.USBIP_PORT,
                 pacing: FullSpeedPacing | None = None) -> None:
        items = list(devices.items()) if isinstance(devices, Mapping) else [
            (f"1-{k + 1}", backend) for k, backend in enumerate(devices)]
        if not items:
            raise ValueError("a USB/IP server exports at least one device")
        self.devices: dict[str, ExportedDevice] = {}
        for k, (busid, backend) in enumerate(items):
            self.devices[busid] = ExportedDevice(backend, busid, busnum=1, devnum=k + 2, path=f"/latpanel/usb1/{busid}")
        self.host, self.port = host, port
        self.pacing = pacing if pacing is not None else FullSpeedPacing()
        self._sock: socket.socket | None = None
        self._wake_r, self._wake_w = socket.socketpair()
        self._lock = threading.Lock()
        self._threads: set[threading.Thread] = set()
        self._accept_thread: threading.Thread | None = None
        self._closed = False
        # on_session(busid, peer "HOST:PORT", attached): an import began (True) or its connection
        # ended (False); called from the connection's thread (`latpanel sim` reports it on stderr)
        self.on_session: Callable[[str, str, bool], None] | None = None

    # ---- life
    def start(self) -> UsbipServer:
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.host, self.port))
        except OSError:
            sock.close()
            raise
        sock.listen(16)
        self._sock = sock
        self.port = sock.getsockname()[1]
        self._accept_thread = threading.Thread(target=self._accept_loop, name=f"usbip-accept-{self.port}",
                                               daemon=True)
        self._accept_thread.start()
        return self

    @property
    def address(self) -> tuple[str, int]:
        return self.host, self.port

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            sessions = [d.session for d in self.devices.values() if d.session is not None]
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass
        if self._accept_thread is not None:
            self._accept_thread.join()
        for s in sessions:
            s.kill()
        for t in list(self._threads):
            t.join(timeout=5)
        _close(self._wake_r)
        _close(self._wake_w)

    def __enter__(self) -> UsbipServer:
        return self if self._sock is not None else self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- connections
    def _accept_loop(self) -> None:
        assert self._sock is not None
        try:
            while True:
                ready, _, _ = select.select([self._sock, self._wake_r], [], [])
                if self._wake_r in ready:
                    return
                try:
                    conn, _addr = self._sock.accept()
                except OSError:
                    continue
                with self._lock:
                    if self._closed:
                        _close(conn)
                        return
                    t = threading.Thread(target=self._serve, args=(conn,), name=f"usbip-conn-{self.port}",
                                         daemon=True)
                    self._threads.add(t)
                t.start()
        finally:
            _close(self._sock)

    def _serve(self, conn: socket.socket) -> None:
        try:
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.settimeout(OP_TIMEOUT_S)
            try:
                code, busid = wire.recv_op_request(lambda n: wire.recv_exact(conn, n))
            except wire.WireError as exc:
                log.warning("usbip: %s; closing the connection", exc)
                return
            except (EOFError, OSError):
                return
            if code == wire.OP_REQ_DEVLIST:
                conn.sendall(wire.encode_op_rep_devlist(self._records()))
            else:
                self._import(conn, busid)
        except OSError:
            pass
        finally:
            _close(conn)
            with self._lock:
                self._threads.discard(threading.current_thread())

    def _records(self) -> list[wire.DeviceRecord]:
        records = []
        for device in self.devices.values():
            try:
                records.append(device.record())
            except Exception as exc:  # a backend with broken descriptors is not listed
                log.warning("usbip %s: not listed: %s", device.busid, exc)
        return records

    def _import(self, conn: socket.socket, busid: str) -> None:
        device = self.devices.get(busid)
        with self._lock:
            free = device is not None and device.session is None and not self._closed
            if free:
                device.session = _Reserved()  # held while the device is set up
        if not free:
            conn.sendall(wire.encode_op_rep_import(None, wire.ST_ERROR))
            return
        try:
            try:
                record = device.record()
                _dev, config, _speed = device.descriptors()
                with device.lock:
                    device.backend.bus_reset()
                    if device.backend.control(setup_packet(0x00, SET_ADDRESS, device.devnum), b"") is None:
                        log.warning("usbip %s: the device stalled SET_ADDRESS %d", busid, device.devnum)
            except Exception as exc:
                log.warning("usbip %s: cannot be imported: %s", busid, exc)
                conn.sendall(wire.encode_op_rep_import(None, wire.ST_ERROR))
                return
            session = _Session(conn, device, config, self.pacing)
            with self._lock:
                device.session = session
                device.imports += 1
                closed = self._closed
            if closed:
                return
            conn.sendall(wire.encode_op_rep_import(record))
            conn.settimeout(None)
            peer = _peer(conn)
            self._report(busid, peer, True)
            try:
                session.run()
            finally:
                self._report(busid, peer, False)
        finally:
            with self._lock:
                device.session = None

    def _report(self, busid: str, peer: str, attached: bool) -> None:
        if self.on_session is not None:
            try:
                self.on_session(busid, peer, attached)
            except Exception:  # a report must never end a session
                log.exception("usbip: on_session failed")
