"""`latpanel stream` into the emulated STM32F405 (latpanel.emu) as a user runs it: `latpanel sim
--board stm32f4` serves the real binary on a pty, `latpanel stream` sends a moving pattern to it, and
`latpanel info` then reads the board's own counters. No frame is refused (no NAK), and the board saw
no damaged packet: no CRC, framing or frame-CRC error and no NAK sent (protocol/SPEC.md STATS).

The emulated board runs slower than real time while it scans (see README, "The emulated STM32F4
board": about a seventh of it), so the stream is paced slowly; the rate the link carries in emulated
time is measured by bench/emu_stream.py."""
from __future__ import annotations

import json
import select
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("unicorn")
if shutil.which("arm-none-eabi-gcc") is None:
    pytest.skip("arm-none-eabi-gcc not installed", allow_module_level=True)

from firmware_build import make_firmware  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "hw_layouts" / "hex256.json"
CLI = [sys.executable, "-m", "latpanel"]


def start_board(tmp_path, *options) -> tuple[subprocess.Popen, str]:
    """`latpanel sim --board stm32f4` on hex256's real binary, as fast as it emulates: the process
    and the pty it prints first."""
    out, _ = make_firmware("stm32f4", "hw_layouts/hex256.json")
    sim = subprocess.Popen(CLI + ["sim", "--board", "stm32f4", "--image", str(out / "latpanel-full.bin"),
                                  "--layout", str(LAYOUT), "--speed", "0", *options],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    ready, _, _ = select.select([sim.stdout], [], [], 60)
    pty = sim.stdout.readline().strip() if ready else ""
    if not pty.startswith("/dev/"):
        sim.kill()
        raise AssertionError(f"latpanel sim printed no pty path: {pty!r} {sim.communicate()[1]}")
    return sim, pty


def test_latpanel_stream_to_the_emulated_board_is_answered_without_link_errors(tmp_path):
    sim, pty = start_board(tmp_path, "--duration", "300")
    try:
        r = subprocess.run(CLI + ["stream", "--port", pty, "--layout", str(LAYOUT), "--frames", "3", "--fps", "0.5",
                                  "--timeout", "30", "pattern:walk", "--json"],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        summary = json.loads(r.stdout)
        assert summary["frames_submitted"] == 3 and summary["frames_naked"] == 0 and summary["naks"] == {}
        assert summary["frames_shown"] >= 1 and summary["error"] is None
        r = subprocess.run(CLI + ["info", "--port", pty, "--json", "--timeout", "30"],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        stats = json.loads(r.stdout)["stats"]
        # as many as the stream could send: on a busy machine the emulation is slower than the
        # stream's wall-clock pacing, and the newest frame wins over one still waiting for a credit
        assert 1 <= stats["frames_received"] <= summary["frames_sent"], stats
        assert (stats["crc_errors"], stats["frame_crc_errors"], stats["framing_errors"], stats["naks_sent"]) == \
            (0, 0, 0, 0), stats
    finally:
        sim.terminate()
        sim.wait(timeout=60)


def test_the_emulated_board_s_light_goes_to_record_and_snapshot(tmp_path):
    """`--record` and `--snapshot` of the emulated board: after solid red frames are streamed and
    kept, the last recorded frame has every cell red and nothing else (the pins' light through the
    inverse CIE table: red below full, as the drive lights part of each row's time), and the
    snapshot picture exists with red in it."""
    record, snapshot = tmp_path / "run.npz", tmp_path / "panel.png"
    sim, pty = start_board(tmp_path, "--record", str(record), "--snapshot", str(snapshot))
    try:
        # two reds: `--keep` ends once the board has taken the frame, at a refresh's start, and the
        # pins show it only when that refresh is over; the second frame is taken at a later
        # refresh's start, so the first one's refresh is over (recorded) whatever the machine's load
        for red in ("FF0000", "F00000"):
            r = subprocess.run(CLI + ["stream", "--port", pty, "--layout", str(LAYOUT), "--timeout", "30", "--keep",
                                      f"pattern:solid:{red}"], capture_output=True, text=True, timeout=300)
            assert r.returncode == 0, r.stderr
    finally:
        sim.send_signal(signal.SIGINT)
        _, err = sim.communicate(timeout=120)
    assert sim.returncode == 0, err
    cells = np.load(record)["cells"][-1]
    assert cells.shape == (256, 3)
    assert (cells[:, 1:] == 0).all() and (cells[:, 0] == cells[0, 0]).all() and 128 < cells[0, 0] <= 255
    import cv2

    picture = cv2.imread(str(snapshot))  # BGR
    assert picture is not None and (picture[:, :, 2] > 128).any()
