"""The link between the host's bytes and a simulated panel, in the simulator's virtual time.

Each direction is a `Channel`: bytes put in at a virtual time come out later, paced like a real
8N1 UART when a baud rate is set (10 line bits per byte: start, 8 data, stop, so B baud carry B/10
bytes per second), after a fixed latency, with injected faults:

- `ber`: bit-error rate; each of the 8 data bits of a byte flips with this probability (start and
  stop bits are not modelled, so a hit never loses a byte, it only corrupts it);
- `drop`: byte-drop probability; a dropped byte still takes its time on the line;
- `disconnect()` / `reconnect()`: while disconnected, bytes in flight and bytes sent are lost.

Faults come from a seeded numpy RNG (one per channel, both derived from `seed`), so a run is
reproducible. The model only moves bytes in virtual time; the runner decides when to look.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

NS = 1_000_000_000
BITS_PER_BYTE = 10  # 8N1


@dataclass(frozen=True)
class LinkConfig:
    """The link's parameters; `baud` None or 0: no pacing (bytes arrive after `latency_ns` only)."""

    baud: int | None = None
    latency_ns: int = 0
    ber: float = 0.0
    drop: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.baud is not None and self.baud < 0:
            raise ValueError(f"baud must be >= 0, not {self.baud}")
        if self.latency_ns < 0:
            raise ValueError(f"latency must be >= 0, not {self.latency_ns} ns")
        for name in ("ber", "drop"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], not {p}")

    @property
    def byte_ns(self) -> float:
        """Line time of one byte, in ns (0 without pacing)."""
        return BITS_PER_BYTE * NS / self.baud if self.baud else 0.0


class Channel:
    """One direction: put(bytes, now_ns), take(now_ns) -> the bytes that arrived by then."""

    def __init__(self, config: LinkConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng
        self.connected = True
        # (first byte's arrival ns, bytes) chunks, arrival times nondecreasing
        self._queue: deque[tuple[float, bytes]] = deque()
        self._line_free = 0.0  # when the transmitter finishes the bytes already put
        self.bytes_in = 0  # bytes put while connected
        self.bytes_out = 0  # bytes delivered
        self.bits_flipped = 0
        self.bytes_dropped = 0
        self.bytes_lost = 0  # put or in flight while disconnected

    def put(self, data: bytes, now_ns: float) -> None:
        if not data:
            return
        if not self.connected:
            self.bytes_lost += len(data)
            return
        cfg = self.config
        self.bytes_in += len(data)
        start = max(float(now_ns), self._line_free)
        step = cfg.byte_ns
        self._line_free = start + step * len(data)
        if cfg.ber or cfg.drop:
            data, keep = self._faults(data)  # arrival times unchanged: dropped bytes leave gaps
            if keep is not None:
                # cut at the dropped bytes into runs, each with its own first-byte arrival time
                idx = np.flatnonzero(keep)
                arr = np.frombuffer(data, np.uint8)
                if len(idx) == 0:
                    return
                breaks = np.flatnonzero(np.diff(idx) != 1) + 1
                for run in np.split(idx, breaks):
                    first = int(run[0])
                    self._queue.append((start + step * (first + 1) + cfg.latency_ns,
                                        arr[first:int(run[-1]) + 1].tobytes()))
                return
        # a byte has arrived once its stop bit is in: the first at start + one byte time
        self._queue.append((start + step + cfg.latency_ns, bytes(data)))

    def _faults(self, data: bytes) -> tuple[bytes, np.ndarray | None]:
        """The bytes with bit errors, and the mask of bytes kept (None: all kept)."""
        cfg = self.config
        n = len(data)
        keep = None
        out = data
        if cfg.ber:
            flips = int(self.rng.binomial(8 * n, cfg.ber))
            if flips:
                arr = np.frombuffer(data, np.uint8).copy()
                pos = self.rng.integers(0, 8 * n, flips)
                np.bitwise_xor.at(arr, pos >> 3, (1 << (pos & 7)).astype(np.uint8))
                self.bits_flipped += flips
                out = arr.tobytes()
        if cfg.drop:
            keep = self.rng.random(n) >= cfg.drop
            dropped = n - int(keep.sum())
            self.bytes_dropped += dropped
            if not dropped:
                keep = None
        return out, keep

    def next_arrival_ns(self) -> float | None:
        """When the next byte arrives, or None when nothing is in flight."""
        return self._queue[0][0] if self._queue else None

    def take(self, now_ns: float) -> bytes:
        """Every byte that has arrived by now_ns, in order."""
        out = []
        step = self.config.byte_ns
        q = self._queue
        while q and q[0][0] <= now_ns:
            t0, data = q[0]
            if step:
                count = min(len(data), int((now_ns - t0) // step) + 1)
            else:
                count = len(data)
            if count == len(data):
                q.popleft()
                out.append(data)
            else:
                out.append(data[:count])
                q[0] = (t0 + step * count, data[count:])
                break
        got = b"".join(out)
        self.bytes_out += len(got)
        return got

    def disconnect(self) -> None:
        self.connected = False
        self.bytes_lost += sum(len(d) for _, d in self._queue)
        self._queue.clear()

    def reconnect(self, now_ns: float) -> None:
        self.connected = True
        self._line_free = max(self._line_free, float(now_ns))

    def counters(self) -> dict:
        return {"bytes_in": self.bytes_in, "bytes_out": self.bytes_out, "bits_flipped": self.bits_flipped,
                "bytes_dropped": self.bytes_dropped, "bytes_lost": self.bytes_lost}


class Link:
    """Both directions: `to_panel` (host -> panel) and `to_host` (panel -> host)."""

    def __init__(self, config: LinkConfig | None = None) -> None:
        self.config = config or LinkConfig()
        seeds = np.random.SeedSequence(self.config.seed).spawn(2)
        self.to_panel = Channel(self.config, np.random.default_rng(seeds[0]))
        self.to_host = Channel(self.config, np.random.default_rng(seeds[1]))

    @property
    def connected(self) -> bool:
        return self.to_panel.connected

    def disconnect(self) -> None:
        self.to_panel.disconnect()
        self.to_host.disconnect()

    def reconnect(self, now_ns: float) -> None:
        self.to_panel.reconnect(now_ns)
        self.to_host.reconnect(now_ns)

    def next_arrival_ns(self) -> float | None:
        times = [t for t in (self.to_panel.next_arrival_ns(), self.to_host.next_arrival_ns()) if t is not None]
        return min(times) if times else None

    def counters(self) -> dict:
        return {"to_panel": self.to_panel.counters(), "to_host": self.to_host.counters()}
