"""`latpanel sim`: a simulated panel behind a pseudo-terminal.

Creates a pty, prints the path of its slave end as the first line on stdout (flushed), then serves:
bytes a program writes to that path go through the link model to the SimPanel, the panel's answers
come back the same way. The slave end stays open here, so programs can open and close it as often as
they like; what the panel sends while nobody reads is dropped once the pty's buffer is full (a UART
with nobody listening). SIGINT or SIGTERM ends the run; the outputs (snapshot, video, record) are
written on the way out.
"""
from __future__ import annotations

import errno
import os
import select
import signal
import sys
import time
import tty


class PtyServer:
    def __init__(self, runner) -> None:
        self.runner = runner
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.dropped = 0
        self._stop = False
        # the runner's worker writes a byte here when the panel's answer has arrived, so that the
        # loop below passes it on at once instead of at its next poll (a PING took 10 ms so)
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)

    def _output_arrived(self) -> None:
        try:
            os.write(self._wake_w, b"\0")
        except BlockingIOError:  # the pipe is full: the loop is awake anyway
            pass

    def stop(self, *_args) -> None:
        self._stop = True

    def serve(self, duration_ns: int | None = None, poll_s: float = 0.01) -> None:
        """Until stop() (or a signal handler calling it), or until duration_ns of virtual time."""
        runner = self.runner
        runner.on_output = self._output_arrived
        runner.start()
        pending = b""
        while not self._stop:
            if not runner.running:
                break
            ready, _, _ = select.select([self.master, self._wake_r], [], [], poll_s)
            if self._wake_r in ready:
                try:
                    os.read(self._wake_r, 4096)
                except BlockingIOError:
                    pass
            if self.master in ready:
                try:
                    data = os.read(self.master, 65536)
                except OSError as exc:
                    if exc.errno not in (errno.EAGAIN, errno.EIO):
                        raise
                    data = b""
                if data:
                    runner.write(data)
            pending += runner.read(-1, 0)
            if pending:
                try:
                    n = os.write(self.master, pending)
                except OSError as exc:
                    if exc.errno not in (errno.EAGAIN, errno.EIO):
                        raise
                    n = 0
                pending = pending[n:]
                if len(pending) > 65536:  # nobody reads: drop the oldest
                    self.dropped += len(pending) - 65536
                    pending = pending[-65536:]
            if duration_ns is not None and runner.now_ns >= duration_ns:
                break

    def close(self) -> None:
        self.runner.on_output = None
        for fd in (self.master, self.slave, self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass


def run(runner, finish, duration_ns: int | None = None, announce=(), use_pty: bool = True) -> None:
    """Serve runner on a new pty until SIGINT/SIGTERM; then finish() writes the outputs. The pty's
    path is the first line on stdout, the `announce` lines (the view's URL) the next ones. Without
    use_pty (the board's link is its USB device, `--usbip`) there is no pty: the first announce line
    (the device's usbip:// URL) comes first, and the run only waits for the signal."""
    server = PtyServer(runner) if use_pty else _NoPty(runner)
    previous = {s: signal.signal(s, server.stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if use_pty:
            print(server.path, flush=True)
        for line in announce:
            print(line, flush=True)
        where = server.path if use_pty else (announce[0] if announce else "USB")
        print(f"latpanel sim: serving {runner.layout_path} on {where} (SIGINT or SIGTERM ends it)",
              file=sys.stderr, flush=True)
        server.serve(duration_ns)
    finally:
        try:
            runner.stop()
            finish()
        finally:
            server.close()
            for s, h in previous.items():
                signal.signal(s, h)


class _NoPty:
    """The serve loop without a pty: the runner runs until stop(), its end, or duration_ns."""

    def __init__(self, runner) -> None:
        self.runner = runner
        self._stop = False

    def stop(self, *_args) -> None:
        self._stop = True

    def serve(self, duration_ns: int | None = None, poll_s: float = 0.01) -> None:
        self.runner.start()
        while not self._stop and self.runner.running:
            if duration_ns is not None and self.runner.now_ns >= duration_ns:
                break
            time.sleep(poll_s)

    def close(self) -> None:
        pass
