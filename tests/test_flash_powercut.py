"""Power-cut safety of the firmware update, on the simulator's flash file.

A `latpanel sim --flash-file F` process is killed with SIGKILL (a power cut: nothing is flushed,
no handler runs) at 100 random moments while `latpanel flash` updates it, and started again on the
same file. Each time it must come up — answer HELLO with the bootloader's INFO or with a valid
application's INFO, whose version is the old or the new image's, never anything else — and a new
`latpanel flash` must then succeed. Kill moments are uniform over the update itself: from the
moment the flasher has started (its start-up until it parses its arguments is measured in the
same lane and skipped) to the end of a whole run (measured from a blank flash file), so they
fall before, in and after the window in which the device has no bootable image; the test also
checks that both outcomes occurred, so it cannot pass by killing only at harmless moments. Four
lanes (each its own simulator and flash file) run side by side to keep it short.
"""
from __future__ import annotations

import json
import os
import random
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import serial

from latpanel.flash.image import read_image, version_text, write_image
from latpanel.protocol import Packet, StreamDecoder
from latpanel.protocol.messages import Hello, Info, decode_packet, wire

ROOT = Path(__file__).resolve().parent.parent
LAYOUT = ROOT / "hw_layouts" / "quad1024.json"
CLI = [sys.executable, "-m", "latpanel"]
KILLS = 100
LANES = 4
BAUD = 4_000_000
IN_BOOTLOADER = 0x02


@pytest.fixture(scope="module")
def images(tmp_path_factory):
    """Two images for the simulator's board and layout that differ in every sector."""
    from firmware_build import make_firmware

    out, _ = make_firmware("host", LAYOUT)
    built = read_image((out / "latpanel.lpfw").read_bytes())
    other = bytearray(built.payload)
    for i in range(0, len(other), 4096):  # every 16 KB sector (and more) differs
        other[i] ^= 0x5A
    d = tmp_path_factory.mktemp("images")
    a, b = d / "a.lpfw", d / "b.lpfw"
    a.write_bytes(write_image(built.payload, built.board_id, built.layout_id, built.firmware_version,
                              built.load_address))
    b.write_bytes(write_image(bytes(other), built.board_id, built.layout_id, built.firmware_version + 1,
                              built.load_address))
    return {a: built.firmware_version, b: built.firmware_version + 1}


def start_sim(flash_file: Path) -> tuple[subprocess.Popen, str]:
    """The simulator on flash_file; its stderr goes to flash_file + ".log" (appended), which a
    failure message quotes."""
    with open(f"{flash_file}.log", "a") as log:
        proc = subprocess.Popen([*CLI, "sim", "--layout", str(LAYOUT), "--flash-file", str(flash_file),
                                 "--baud", str(BAUD)], stdout=subprocess.PIPE, stderr=log, text=True, cwd=ROOT)
    ready, _, _ = select.select([proc.stdout], [], [], 60)
    assert ready, "the simulator printed no pty path"
    path = proc.stdout.readline().strip()
    assert path.startswith("/dev/"), path
    return proc, path


def hold(path: str) -> int:
    """An fd on the pty's slave, never read: while it is open the kernel keeps the pty's number,
    so after the simulator is killed a flasher that opens `path` late finds no device instead of
    the next simulator another lane started on the same /dev/pts number."""
    return os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)


def probe(path: str, timeout: float = 10.0) -> Info:
    """HELLO until an INFO comes: what the device says it is running."""
    with serial.Serial(path, timeout=0.05) as port:
        port.write(b"\x00")
        decoder = StreamDecoder(max_payload=1024)
        deadline = time.monotonic() + timeout
        seq = 0
        while time.monotonic() < deadline:
            port.write(wire(Hello(host_version=1), seq))
            seq += 1
            until = time.monotonic() + 0.5
            while time.monotonic() < until:
                for event in decoder.feed(port.read(4096)):
                    if isinstance(event, Packet):
                        msg = decode_packet(event)
                        if isinstance(msg, Info):
                            return msg
    raise AssertionError(f"the simulator on {path} did not answer HELLO within {timeout} s")


def flash(image: Path, path: str) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, "flash", str(image), "--port", path, "--json"], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)


def startup_s() -> float:
    """How long `latpanel flash` takes before it could open a port: a run whose image is missing
    stops right there (exit 2). The fastest of three."""
    best = float("inf")
    for _ in range(3):
        t0 = time.monotonic()
        r = subprocess.run([*CLI, "flash", "/nonexistent/x.lpfw", "--port", "/dev/null"], capture_output=True,
                           text=True, timeout=60, cwd=ROOT)
        best = min(best, time.monotonic() - t0)
        assert r.returncode == 2, r.stderr
    return best


def kill(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    proc.stdout.close()


def sim_said(proc: subprocess.Popen, flash_file: Path) -> str:
    """For a failure message: whether the simulator still runs, and the end of its log."""
    state = "running" if proc.poll() is None else f"exited with {proc.returncode}"
    log = Path(f"{flash_file}.log").read_text(errors="replace").splitlines()[-5:]
    return f"simulator {state}; its log ends: {log}"


def lane(index: int, kills: int, images: dict[Path, int], work: Path, outcomes: list, errors: list) -> None:
    rng = random.Random(1000 + index)
    order = list(images)
    flash_file = work / f"lane{index}.flash"
    proc = None
    try:
        proc, path = start_sim(flash_file)
        # A whole run from a blank flash file measures how long an update takes here.
        t0 = time.monotonic()
        first = flash(order[0], path)
        full = time.monotonic() - t0
        # (a machine so busy that the start-up took half a run still gets kill moments over the update)
        start = min(startup_s(), full / 2)
        assert first.returncode == 0, first.stderr
        current = order[0]
        for k in range(kills):
            target = order[1] if current == order[0] else order[0]  # a real change: every sector
            at = rng.uniform(start, full)
            guard = hold(path)
            run = subprocess.Popen([*CLI, "flash", str(target), "--port", path, "--json"], stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True, cwd=ROOT)
            time.sleep(at)
            kill(proc)  # the power cut
            try:
                _, err = run.communicate(timeout=60)
            finally:
                os.close(guard)
            lines = [line for line in err.splitlines() if line.strip()]
            assert run.returncode in (0, 1), (run.returncode, err)
            assert run.returncode == 0 or len(lines) == 1, f"not one line: {err!r}"
            proc, path = start_sim(flash_file)
            info = probe(path)
            if info.flags & IN_BOOTLOADER:
                outcomes.append(("bootloader", at / full))
            else:
                assert info.firmware_version in (images[current], images[target]), hex(info.firmware_version)
                outcomes.append(("old" if info.firmware_version == images[current] else "new", at / full))
            # ... and a new flash then succeeds, whatever state the cut left.
            again = flash(target, path)
            assert again.returncode == 0, f"kill {k} at {at:.3f} s: {again.stderr} ({sim_said(proc, flash_file)})"
            summary = json.loads(again.stdout)
            assert summary["new_version"] == version_text(images[target]), summary
            assert probe(path).firmware_version == images[target]
            current = target
    except BaseException as exc:  # reported by the main thread
        errors.append(exc)
    finally:
        if proc is not None:
            kill(proc)


def test_killed_at_100_random_moments_always_comes_up_and_flashes_again(images, tmp_path):
    outcomes: list = []
    errors: list = []
    per_lane = [KILLS // LANES + (1 if i < KILLS % LANES else 0) for i in range(LANES)]
    threads = [threading.Thread(target=lane, args=(i, n, images, tmp_path, outcomes, errors)) for i, n in
               enumerate(per_lane)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    assert len(outcomes) == KILLS
    kinds = {kind for kind, _ in outcomes}
    counts = {kind: sum(1 for k, _ in outcomes if k == kind) for kind in ("old", "bootloader", "new")}
    print(f"power cuts: came up with the old image {counts['old']}, in the bootloader {counts['bootloader']}, "
          f"with the new image {counts['new']} times (pytest -s shows this)")
    # Cuts landed inside the update (no bootable image: the bootloader came up) and outside it.
    assert "bootloader" in kinds, outcomes
    assert kinds & {"old", "new"}, outcomes
