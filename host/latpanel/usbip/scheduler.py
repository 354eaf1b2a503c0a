"""The URBs of one imported device, carried out against its backend: a host controller in a thread.

Per endpoint (number and direction; EP0 is one queue for both) the URBs wait in submission order
and only the oldest moves, so an endpoint's URBs complete in order. Each frame (pacing.py):
- EP0: every pending control URB is handed to backend.control() whole and completes (STALL, i.e.
  None, is -EPIPE). A SetPortFeature(PORT_RESET) request (class, other, wValue 4) is a bus reset,
  as the Linux stub treats it (drivers/usb/usbip/stub_rx.c, is_reset_device).
- interrupt endpoints: one packet each, every bInterval frames;
- bulk endpoints: round-robin, one packet per endpoint per turn, within the frame's bulk budget.
An OUT URB is cut into wMaxPacketSize packets (plus a zero-length packet for a length of 0, or with
URB_ZERO_PACKET when the length is a multiple of wMaxPacketSize); a NAK (transfer_out False) leaves
the packet for the next frame. An IN URB asks for packets of min(wMaxPacketSize, room left) and
completes on a short packet or when full; a NAK (None) waits for the next frame, as long as it takes
or until it is unlinked. EndpointHalted from the backend completes the URB with -EPIPE, a packet
larger than asked for with -EOVERFLOW, any other backend exception with -EPROTO (logged). A URB for
an endpoint that the configuration does not have completes with -ENOENT (usb_submit_urb's answer).
DeviceGone from the backend (the device left the bus) ends everything: no URB completes, no further
backend call is made, and `on_gone` (the session's kill) closes the connection.

Unlink (usbip_protocol.rst, "Architecture", the UNLINK diagrams): a URB still queued is removed and
RET_UNLINK says -ECONNRESET (no RET_SUBMIT follows); one already completed gets RET_UNLINK 0 (its
RET_SUBMIT went first). Replies go to `send`, which must not block (the server's writer queue);
everything here happens under the device's lock, so a reply's place in the stream is its order.
"""
from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable

from . import wire
from .backend import DeviceGone, EndpointHalted, UsbDeviceBackend
from .descriptors import BULK, INTERRUPT, Configuration, Endpoint
from .pacing import FrameClock, FullSpeedPacing

log = logging.getLogger(__name__)

URB_ZERO_PACKET = 0x0040  # include/linux/usb.h transfer_flags
EPROTO = 71


class _Urb:
    __slots__ = ("cmd", "address", "endpoint", "buf", "offset", "zlp_sent")

    def __init__(self, cmd: wire.CmdSubmit, endpoint: Endpoint | None) -> None:
        self.cmd = cmd
        self.address = cmd.ep | (0x80 if cmd.direction == wire.DIR_IN else 0)
        self.endpoint = endpoint
        self.buf = bytearray()
        self.offset = 0
        self.zlp_sent = False


def _is_port_reset(setup: bytes) -> bool:
    return setup[0] == 0x23 and setup[1] == 0x03 and setup[2:4] == b"\x04\x00"


class UrbScheduler:
    def __init__(self, backend: UsbDeviceBackend, lock: threading.RLock, config: Configuration,
                 pacing: FullSpeedPacing, send: Callable[[bytes], None], name: str = "usbip",
                 on_gone: Callable[[], None] | None = None) -> None:
        self.backend, self.pacing, self._send, self._on_gone = backend, pacing, send, on_gone
        self.gone = False
        self._cond = threading.Condition(lock)
        self._endpoints = config.endpoints()
        self._queues: dict[tuple[int, int], deque[_Urb]] = {}
        self._next_due: dict[tuple[int, int], int] = {}  # interrupt endpoints: next frame to poll
        self._rr = 0
        self._stopped = False
        self.completed = 0
        self._thread = threading.Thread(target=self._run, name=f"{name}-urbs", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        with self._cond:
            self._stopped = True
            self._queues.clear()
            self._cond.notify_all()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join()

    # ---- from the connection's reader
    def submit(self, cmd: wire.CmdSubmit) -> None:
        key = (0, 0) if cmd.ep == 0 else (cmd.ep, cmd.direction)
        endpoint = None
        if cmd.ep:
            endpoint = self._endpoints.get(cmd.ep | (0x80 if cmd.direction == wire.DIR_IN else 0))
        with self._cond:
            if self._stopped:
                return
            urb = _Urb(cmd, endpoint)
            if cmd.ep and (endpoint is None or endpoint.type not in (BULK, INTERRUPT)):
                status = -wire.ENOENT if endpoint is None else -wire.EINVAL
                self._reply(urb, status)
                return
            self._queues.setdefault(key, deque()).append(urb)
            self._cond.notify_all()

    def unlink(self, cmd: wire.CmdUnlink) -> None:
        with self._cond:
            for queue in self._queues.values():
                for urb in queue:
                    if urb.cmd.seqnum == cmd.unlink_seqnum:
                        queue.remove(urb)
                        self._send(wire.RetUnlink(cmd.seqnum, -wire.ECONNRESET).encode())
                        return
            self._send(wire.RetUnlink(cmd.seqnum, 0).encode())

    # ---- the host controller
    def _run(self) -> None:
        with self._cond:
            clock = FrameClock(self.pacing, time.monotonic())
            while not self._stopped:
                if not self._pending():
                    clock.idle()
                    self._cond.wait()
                    continue
                clock.advance(time.monotonic())
                self._service(clock)
                if self._pending() and not self._stopped:
                    self._cond.wait(max(clock.until_next_frame(time.monotonic()), 0.0))

    def _pending(self) -> bool:
        return any(self._queues.values())

    def _service(self, clock: FrameClock) -> None:
        try:
            self._service_endpoints(clock)
        except DeviceGone:
            log.info("usbip: the device left the bus; ending the session")
            self.gone = True
            self._stopped = True
            self._queues.clear()
            if self._on_gone is not None:
                self._on_gone()

    def _service_endpoints(self, clock: FrameClock) -> None:
        control = self._queues.get((0, 0))
        while control:
            self._control(control[0])
        for key, queue in list(self._queues.items()):
            if not queue or key == (0, 0) or queue[0].endpoint.type != INTERRUPT:
                continue
            if self.pacing.interrupt_interval:
                if clock.frame < self._next_due.get(key, 0):
                    continue
                self._next_due[key] = clock.frame + max(1, queue[0].endpoint.interval)
                self._packet(queue[0])
            else:
                while queue and self._packet(queue[0]):
                    pass
        bulk = [k for k, q in self._queues.items() if q and k != (0, 0) and q[0].endpoint.type == BULK]
        if not bulk:
            return
        self._rr = (self._rr + 1) % len(bulk)
        order = bulk[self._rr:] + bulk[:self._rr]
        blocked: set[tuple[int, int]] = set()
        while clock.bulk_available() and len(blocked) < len(order):
            for key in order:
                if key in blocked:
                    continue
                queue = self._queues.get(key)
                if not queue:
                    blocked.add(key)
                    continue
                if not clock.bulk_available():
                    break
                if self._packet(queue[0]):
                    clock.take_bulk()
                else:
                    blocked.add(key)

    def _control(self, urb: _Urb) -> None:
        cmd = urb.cmd
        try:
            if _is_port_reset(cmd.setup):
                self.backend.bus_reset()
                self._complete(urb, 0)
                return
            got = self.backend.control(bytes(cmd.setup), bytes(cmd.data) if cmd.direction == wire.DIR_OUT else b"")
        except DeviceGone:
            raise
        except Exception:
            log.exception("backend.control failed")
            self._complete(urb, -EPROTO)
            return
        if got is None:
            self._complete(urb, -wire.EPIPE)
        elif cmd.direction == wire.DIR_IN:
            urb.buf += bytes(got[:cmd.length])
            self._complete(urb, 0)
        else:
            urb.offset = cmd.length
            self._complete(urb, 0)

    def _packet(self, urb: _Urb) -> bool:
        """One transaction on the URB's endpoint; False for a NAK (nothing moved)."""
        mps = max(1, urb.endpoint.max_packet)
        cmd = urb.cmd
        try:
            if cmd.direction == wire.DIR_OUT:
                chunk = cmd.data[urb.offset:urb.offset + mps]
                if not self.backend.transfer_out(urb.address, bytes(chunk)):
                    return False
                urb.offset += len(chunk)
                if not chunk:
                    urb.zlp_sent = True
                if urb.offset >= cmd.length and not self._needs_zlp(urb, mps):
                    self._complete(urb, 0)
                return True
            room = cmd.length - len(urb.buf)
            if room <= 0:
                self._complete(urb, 0)
                return True
            want = min(mps, room)
            got = self.backend.transfer_in(urb.address, want)
            if got is None:
                return False
            got = bytes(got)
            if len(got) > want:
                urb.buf += got[:want]
                self._complete(urb, -wire.EOVERFLOW)
                return True
            urb.buf += got
            if len(got) < mps or len(urb.buf) >= cmd.length:
                self._complete(urb, 0)
            return True
        except EndpointHalted:
            self._complete(urb, -wire.EPIPE)
            return True
        except DeviceGone:
            raise
        except Exception:
            log.exception("backend transfer on endpoint 0x%02X failed", urb.address)
            self._complete(urb, -EPROTO)
            return True

    @staticmethod
    def _needs_zlp(urb: _Urb, mps: int) -> bool:
        if urb.zlp_sent:
            return False
        length = urb.cmd.length
        return length == 0 or bool(urb.cmd.transfer_flags & URB_ZERO_PACKET and length % mps == 0)

    def _complete(self, urb: _Urb, status: int) -> None:
        key = (0, 0) if urb.cmd.ep == 0 else (urb.cmd.ep, urb.cmd.direction)
        queue = self._queues.get(key)
        if queue and queue[0] is urb:
            queue.popleft()
        self._reply(urb, status)

    def _reply(self, urb: _Urb, status: int) -> None:
        if urb.cmd.direction == wire.DIR_IN:
            data = bytes(urb.buf)
            reply = wire.RetSubmit(urb.cmd.seqnum, status, len(data), data)
        else:
            reply = wire.RetSubmit(urb.cmd.seqnum, status, urb.offset)
        self.completed += 1
        self._send(reply.encode())
