"""The host board build (`make firmware BOARD=host`): the same core on the host port, driven like a
panel over a pseudo-terminal with `latpanel info` and a frame sent with the Python codec."""
import json
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from firmware_build import build_root, make_firmware
from test_firmware_qemu import info_json, latpanel, send_frame

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def host_panel():
    out, _ = make_firmware("host", "hw_layouts/quad1024.json")
    exe = out / "latpanel"
    proc = subprocess.Popen([str(exe), "--pty"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        pty = proc.stdout.readline().strip()
        assert pty.startswith("/dev/"), f"no pty path from the host firmware: {pty!r}"
        yield pty
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_host_firmware_reports_its_layout_and_shows_a_frame(host_panel):
    layout = json.loads(latpanel("layout", "check", str(ROOT / "hw_layouts" / "quad1024.json"), "--json").stdout)
    first = info_json(host_panel)
    info = first["info"]
    assert info["layout_id"] == layout["layout_id"] and info["board_id"] == 1
    assert info["cells_per_module"] * info["module_count"] == layout["cells"] == 1024

    cells = np.random.default_rng(3).integers(0, 256, size=(1024, 3), dtype=np.uint8)
    ack, present = send_frame(host_panel, info, 42, cells)
    assert ack.frame_id == 42
    deadline = time.monotonic() + 10
    while True:
        stats = info_json(host_panel)["stats"]
        if stats["frames_shown"] >= 1 and stats["shown_frame_id"] == 42:
            break
        assert time.monotonic() < deadline, f"frame not shown: {stats}"
        time.sleep(0.2)
    assert stats["shown_frame_crc"] == present.frame_crc
    assert stats["frames_received"] == 1 and stats["crc_errors"] == 0 and stats["refresh_hz_x100"] > 0


def test_firmware_build_refuses_a_missing_layout():
    r = subprocess.run(["make", "--no-print-directory", "firmware", "BOARD=host", "LAYOUT=hw_layouts/nope.json",
                        f"BUILD={build_root()}"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode != 0
    assert "nope.json" in r.stderr + r.stdout


def start_host_firmware(*args):
    exe = build_root() / "firmware" / "host-quad1024" / "latpanel"
    proc = subprocess.Popen([str(exe), "--pty", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    pty = proc.stdout.readline().strip()
    assert pty.startswith("/dev/"), f"no pty path from the host firmware: {pty!r} {proc.stderr.read()}"
    return proc, pty


def test_host_firmware_with_a_flash_file_runs_the_bootloader_and_an_update(host_panel, tmp_path):
    """--flash: a new file is a board with a bootloader and no application; an update by hand
    installs the built image, BOOT starts the application, and a restart on the file boots it."""
    import serial

    from latpanel.flash.image import read_image
    from latpanel.protocol.constants import MsgType
    from test_sim_flash import Device, boot_application, update

    lpfw = (build_root() / "firmware" / "host-quad1024" / "latpanel.lpfw").read_bytes()
    img = read_image(lpfw)
    flash = tmp_path / "board.bin"
    proc, pty = start_host_firmware("--flash", str(flash))
    try:
        with serial.Serial(pty, timeout=0.05) as port:
            dev = Device(None, port=port)
            assert dev.hello().flags == 3
            update(dev, lpfw)
            info = boot_application(dev)
            assert info.flags == 1 and info.firmware_version == img.firmware_version
            assert info.cells_per_module * info.module_count == 1024
            dev.ack(MsgType.SET_BRIGHTNESS, bytes([200]))  # the application serves display messages
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert flash.read_bytes()[16 * 1024:16 * 1024 + img.payload_size] == img.payload
    proc, pty = start_host_firmware("--flash", str(flash))
    try:
        info = info_json(pty)["info"]
        assert info["flags"] == 1 and info["firmware_version"] == img.firmware_version
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_host_firmware_refuses_a_flash_file_larger_than_its_flash(host_panel, tmp_path):
    big = tmp_path / "big.bin"
    big.write_bytes(b"\xff" * (1008 * 1024 + 1))
    exe = build_root() / "firmware" / "host-quad1024" / "latpanel"
    r = subprocess.run([str(exe), "--flash", str(big)], capture_output=True, text=True, timeout=30)
    assert r.returncode == 1 and r.stdout == ""
    assert len(r.stderr.strip().splitlines()) == 1 and "big.bin" in r.stderr, r.stderr
    assert big.stat().st_size == 1008 * 1024 + 1
