"""Runs a SimPanel behind the link model, in one worker thread, in real time or faster.

The panel and the link live in virtual time (ns). `step(dt)` moves both forward synchronously:
the host's bytes go into the link, the panel advances in slices of at most `slice_ns`, after each
slice it gets the bytes that have arrived by then (so a frame is never complete before its last
byte is in), and what it answers goes back through the link to the host's receive buffer.
`start()` runs `step` in a worker thread that keeps virtual time at `speed` x wall time (speed 0:
as fast as the CPU goes); when the simulation cannot keep up it re-anchors and counts `lag_events`.
Every call into the SimPanel happens under `panel_lock`, in the worker thread while it runs.

A firmware reset (RESET, ENTER_BOOTLOADER, BOOT with a flash file) happens inside the panel and is
not a disconnect: the link and both byte queues go on, and the ACK sent before the reset arrives.

Refresh observers (`add_observer(fn)`, fn(runner, refresh_index, frame_id_or_None)) are called from
the panel's on_refresh callback: recorders, snapshot and video writers (output.py).
`SentFrames` decodes the host's stream before the link (what the host meant to send), for pictures
beside the panel and for tests.
"""
from __future__ import annotations

import contextlib
import threading
import time
from collections import OrderedDict

from .link import Link, LinkConfig

SLICE_NS = 250_000  # the panel sees arrived bytes at most this late
MAX_CATCH_UP_NS = 50_000_000  # virtual time done per worker iteration at most
REANCHOR_NS = 500_000_000  # behind wall time by more than this: give up catching up


def _engine():
    from .engine import SimPanel

    return SimPanel


class SentFrames:
    """The frames in the host's byte stream: frame_id -> (N, 3) uint8 cells, the newest `keep`."""

    def __init__(self, keep: int | None = 64) -> None:
        from ..protocol import StreamDecoder

        self.keep = keep
        self.frames: OrderedDict[int, object] = OrderedDict()  # in PRESENT order
        self.last = None  # (frame_id, cells) of the newest complete frame
        self._decoder = StreamDecoder(65535)
        self._chunks: dict[int, list] = {}

    def feed(self, data: bytes) -> None:
        from ..protocol import Packet, decode_packet
        from ..protocol.constants import MsgType
        from ..protocol.errors import ProtocolError
        from ..protocol.frames import reassemble

        for event in self._decoder.feed(data):
            if not isinstance(event, Packet) or event.type not in (MsgType.FRAME_DATA, MsgType.PRESENT):
                continue
            try:
                msg = decode_packet(event)
            except ProtocolError:
                continue
            if event.type == MsgType.FRAME_DATA:
                if msg.offset == 0:
                    self._chunks[msg.frame_id] = []
                self._chunks.setdefault(msg.frame_id, []).append(msg)
                continue
            chunks = self._chunks.pop(msg.frame_id, [])
            try:
                cells = reassemble([*chunks, msg])
            except ProtocolError:
                continue
            self.frames.pop(msg.frame_id, None)
            self.frames[msg.frame_id] = cells
            self.last = (msg.frame_id, cells)
            while self.keep is not None and len(self.frames) > self.keep:
                self.frames.popitem(last=False)


class SimRunner:
    def __init__(self, layout_path: str, link: LinkConfig | None = None, *, board_layout_path: str | None = None,
                 speed: float = 1.0, panel=None, tap_sent: bool | int = False, slice_ns: int = SLICE_NS,
                 flash_file: str | None = None) -> None:
        if speed < 0:
            raise ValueError(f"speed must be >= 0, not {speed}")
        self.layout_path = layout_path
        self.panel = panel if panel is not None else _engine()(layout_path, board_layout_path, flash_file=flash_file)
        self.link = Link(link)
        self.speed = speed
        self.slice_ns = slice_ns
        self.panel_lock = threading.RLock()
        self._io = threading.Condition()
        self._to_send = bytearray()  # host bytes not yet put on the link
        self._received = bytearray()  # panel bytes that arrived at the host
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None  # what ended the worker, if it failed
        self.lag_events = 0
        # virtual time one worker step does at most while catching up; panel_lock is held for a
        # whole step, so a caller that needs the panel often (a USB host: every transaction) wants
        # it short
        self.max_step_ns = MAX_CATCH_UP_NS
        self.observers: list = []
        self.on_output = None  # called (from the worker) when panel bytes have arrived at the host
        self._reader_waiting = threading.Event()  # another thread waits for panel_lock (reading())
        self.sent = SentFrames(None if tap_sent is True else int(tap_sent)) if tap_sent else None
        self.panel.on_refresh(self._on_refresh)

    # ---- host side (any thread)
    def write(self, data: bytes) -> int:
        data = bytes(data)
        with self._io:
            self._to_send += data
        self._wake.set()
        return len(data)

    def read(self, size: int = -1, timeout: float | None = 0.0) -> bytes:
        """Up to size bytes the host has received (all with size < 0); waits up to timeout for the
        first byte (None: forever) while the worker runs."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._io:
            while not self._received and self.running:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    break
                self._io.wait(left if left is not None else 0.1)
            n = len(self._received) if size < 0 else min(size, len(self._received))
            out = bytes(self._received[:n])
            del self._received[:n]
        return out

    @property
    def in_waiting(self) -> int:
        with self._io:
            return len(self._received)

    def reset_input_buffer(self) -> None:
        with self._io:
            self._received.clear()

    def disconnect(self) -> None:
        """Unplug the cable: bytes in flight and bytes sent until reconnect() are lost."""
        with self.reading():
            self.link.disconnect()
        with self._io:
            self._to_send.clear()

    def reconnect(self) -> None:
        with self.reading():
            self.link.reconnect(self.panel.now_ns)

    def add_observer(self, fn) -> None:
        self.observers.append(fn)

    @property
    def now_ns(self) -> int:
        return self.panel.now_ns

    # ---- simulation
    def _on_refresh(self, index: int, frame_id) -> None:
        for fn in self.observers:
            fn(self, index, frame_id)

    def step(self, dt_ns: float) -> None:
        """Move the panel and the link dt_ns of virtual time forward (synchronously)."""
        with self.panel_lock:
            panel, link = self.panel, self.link
            with self._io:
                data = bytes(self._to_send)
                self._to_send.clear()
            if data:
                if self.sent is not None:
                    self.sent.feed(data)
                link.to_panel.put(data, panel.now_ns)
            target = panel.now_ns + int(dt_ns)
            while True:
                now = panel.now_ns
                if now >= target:
                    break
                panel.advance(min(target - now, self.slice_ns))
                arrived = link.to_panel.take(panel.now_ns)
                if arrived:
                    panel.write(arrived)
                out = panel.read()
                if out:
                    link.to_host.put(out, panel.now_ns)
                back = link.to_host.take(panel.now_ns)
                if back:
                    with self._io:
                        self._received += back
                        self._io.notify_all()
                    if self.on_output is not None:
                        self.on_output()

    @contextlib.contextmanager
    def reading(self):
        """panel_lock for a reader in another thread (the live view): a worker that steps without
        pause (speed 0, or behind) would otherwise take the lock again at once, every time, and the
        reader wait for ever; it lets go for a moment after its step while someone waits."""
        self._reader_waiting.set()
        try:
            with self.panel_lock:
                self._reader_waiting.clear()
                yield self.panel
        finally:
            self._reader_waiting.clear()

    def run_for(self, dt_ns: float) -> None:
        self.step(dt_ns)

    def start(self) -> "SimRunner":
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="latpanel-sim", daemon=True)
            self._thread.start()
        return self

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _run(self) -> None:
        try:
            v0, w0 = self.panel.now_ns, time.perf_counter_ns()
            while not self._stop.is_set():
                if self._reader_waiting.is_set():
                    time.sleep(0.0005)  # the reader takes panel_lock now (reading())
                if self.speed == 0:
                    self.step(self.slice_ns * 4)
                    continue
                target = v0 + (time.perf_counter_ns() - w0) * self.speed
                lag = target - self.panel.now_ns
                if lag > REANCHOR_NS:
                    self.lag_events += 1
                    v0, w0 = self.panel.now_ns, time.perf_counter_ns()
                    continue
                if lag < self.slice_ns:
                    self._wake.wait(min(0.002, (self.slice_ns - lag) / self.speed / 1e9 + 1e-4))
                    self._wake.clear()
                    continue
                self.step(min(lag, self.max_step_ns))
        except BaseException as exc:  # reported by stop(); the host side sees a closed link
            self.error = exc
        finally:
            with self._io:
                self._io.notify_all()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join()
        if self.error is not None:
            err, self.error = self.error, None
            raise RuntimeError(f"simulator failed: {err}") from err

    def close(self) -> None:
        try:
            self.stop()
        finally:
            with self.panel_lock:
                self.panel.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
