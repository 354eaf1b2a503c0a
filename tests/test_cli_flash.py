"""`latpanel flash` end to end: against the simulator's flash file (the C bootloader running for
real on it: sim://LAYOUT?flash=FILE in-process, `latpanel sim --flash-file` in a subprocess), and
against FakeBoard (test_flash_update.py) where a moment must be chosen (Ctrl-C mid-update).

Every refusal is checked for its exit status, for being one line on stderr, and for leaving the
device as it was: the same version in INFO and the flash file's bytes unchanged."""
from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import zlib
from pathlib import Path

import pytest

from latpanel.cli import flash as cli_flash
from latpanel.cli import main
from latpanel.flash.image import read_image, write_image
from latpanel.protocol import Packet, StreamDecoder
from latpanel.protocol.constants import ErrorCode, MsgType
from latpanel.stream.transport import Transport

from firmware_build import build_root, make_firmware
from test_flash_update import LAYOUT, FakeBoard, make_image

ROOT = Path(__file__).resolve().parents[1]
LAYOUT_FILE = ROOT / "hw_layouts" / "quad1024.json"
BUILT = build_root() / "firmware" / "host-quad1024" / "latpanel.lpfw"
RECORD = 16 * 1024



@pytest.fixture(scope="module")
def built():
    """The host port's quad1024 image, as `make firmware` writes it."""
    make_firmware("host", LAYOUT_FILE.relative_to(ROOT))
    return read_image(BUILT.read_bytes())


def variant(tmp_path, base, name, *, version=None, board=None, layout=None, payload=None, load=None):
    data = write_image(base.payload if payload is None else payload, base.board_id if board is None else board,
                       base.layout_id if layout is None else layout,
                       base.firmware_version if version is None else version,
                       base.load_address if load is None else load)
    path = tmp_path / name
    path.write_bytes(data)
    return path


def url(flash_file, extra=""):
    return f"sim://{LAYOUT_FILE}?flash={flash_file}&speed=0{extra}"


def flash(capsys, *argv):
    status = main(["flash", *map(str, argv)])
    out, err = capsys.readouterr()
    return status, out, err


def info(capsys, flash_file):
    status = main(["info", "--port", url(flash_file), "--json"])
    out, err = capsys.readouterr()
    assert status == 0, err
    return json.loads(out)


def one_error_line(err):
    lines = [line for line in err.splitlines() if not line.startswith("latpanel: warning:")]
    assert len(lines) == 1 and lines[0].startswith("latpanel: error:"), err
    return lines[0]


class Tap(Transport):
    """A transport that records the types of the messages the host writes through it."""

    def __init__(self, transport):
        self.transport = transport
        self.serial = getattr(transport, "serial", None)  # a sim:// port's runner: the board's clock
        self.decoder = StreamDecoder(65535)
        self.types = []

    def write(self, data):
        self.types += [MsgType(e.type).name for e in self.decoder.feed(data) if isinstance(e, Packet)]
        self.transport.write(data)

    def read(self, timeout):
        return self.transport.read(timeout)

    def close(self):
        self.transport.close()


@pytest.fixture
def tapped(monkeypatch):
    taps = []
    real = cli_flash.open_port

    def open_port(port, baud):
        taps.append(Tap(real(port, baud)))
        return taps[-1]

    monkeypatch.setattr(cli_flash, "open_port", open_port)
    return taps


# ---- image refusals: nothing is opened

@pytest.fixture
def no_port(monkeypatch):
    opened = []
    monkeypatch.setattr(cli_flash, "open_port", lambda *a, **k: opened.append(a) or pytest.fail("port opened"))
    return opened


@pytest.mark.parametrize("keep", [0, 3, 7, 20, 35, 36, 37, 1000, -1])
def test_a_truncated_image_is_refused_with_one_line_before_any_port_is_opened(tmp_path, capsys, no_port, keep):
    data = make_image(size=4096)
    path = tmp_path / "cut.lpfw"
    path.write_bytes(data[:keep] if keep >= 0 else data[:-1])
    status, out, err = flash(capsys, path, "--port", "/dev/never-opened")
    line = one_error_line(err)
    assert status == 2 and out == "" and str(path) in line and not no_port
    assert ("truncated" in line or "too short" in line or "bad magic" in line), line


@pytest.mark.parametrize("where, words", [(40, "payload CRC mismatch"), (13, "header CRC mismatch"),
                                          (0, "not a latpanel firmware image")])
def test_a_flipped_bit_is_refused_with_one_line(tmp_path, capsys, no_port, where, words):
    data = bytearray(make_image(size=4096))
    data[where] ^= 0x10
    path = tmp_path / "flipped.lpfw"
    path.write_bytes(bytes(data))
    status, _, err = flash(capsys, path, "--port", "/dev/never-opened")
    assert status == 2 and words in one_error_line(err)


def test_a_missing_image_and_a_missing_port_argument_are_bad_input(tmp_path, capsys, no_port):
    status, _, err = flash(capsys, tmp_path / "none.lpfw", "--port", "x")
    assert status == 2 and "cannot read" in one_error_line(err)
    path = tmp_path / "ok.lpfw"
    path.write_bytes(make_image(size=100))
    status, _, err = flash(capsys, path)
    assert status == 2 and "--port" in one_error_line(err)


# ---- against FakeBoard: output forms, Ctrl-C

def use_fake(monkeypatch, board):
    monkeypatch.setattr(cli_flash, "open_port", lambda *a, **k: board)


def test_text_summary_is_one_line_on_stdout(tmp_path, capsys, monkeypatch):
    board = FakeBoard()
    board.install(make_image(version=0x000100))
    use_fake(monkeypatch, board)
    path = tmp_path / "new.lpfw"
    path.write_bytes(make_image(version=0x000101, size=100 * 1024))
    status, out, err = flash(capsys, path, "--port", "fake")
    assert status == 0, err
    assert out.count("\n") == 1
    assert out.startswith(f"flashed {path}: firmware 0.1.0 -> 0.1.1 (board host port (simulator), layout {LAYOUT:08x}), "
                          f"1 of 4 sectors written, 3 skipped, 4096 bytes in ")
    # (the same seed: the old image's first 96 KB are the new one's; its last 4 KB differ, being 0xFF-padded)
    assert out.rstrip().endswith(" s")


def test_ctrl_c_mid_update_is_one_line_exit_130_and_leaves_the_bootloader(tmp_path, capsys, monkeypatch):
    board = FakeBoard()
    board.install(make_image(version=0x000100))
    writes = []
    real = board._handle

    def handle(p):
        if p.type == MsgType.FLASH_WRITE:
            writes.append(p)
            if len(writes) == 20:
                raise KeyboardInterrupt
        real(p)

    board._handle = handle
    use_fake(monkeypatch, board)
    path = tmp_path / "new.lpfw"
    path.write_bytes(make_image(version=0x000101, seed=9))
    status, out, err = flash(capsys, path, "--port", "fake")
    assert status == 130 and out == ""
    assert err.count("\n") == 1 and "bootloader" in err and "flash again" in err
    assert board.mode == "boot" and board.closed


def test_port_auto_takes_the_one_device_of_the_images_board(monkeypatch):
    """Through stream.discovery's one probe loop (its probe replaced: which ports answer as which board)."""
    from latpanel.errors import RuntimeFailure, UserError
    from latpanel.stream import discovery

    boards = {"/dev/a": 2, "/dev/b": 1, "/dev/c": None}
    monkeypatch.setattr(discovery, "serial_ports", lambda: [{"port": p} for p in boards])
    for name in ("sim_ptys", "hid_devices", "usb_devices", "sim_usbip_devices"):
        monkeypatch.setattr(discovery, name, lambda: [])
    bauds = set()

    def probe(port, timeout=0.5, baud=2_000_000):
        bauds.add(baud)
        return None if boards[port] is None else {"board": "?", "board_id": boards[port], "layout_id": None,
                                                  "cells": None, "mode": "bootloader"}

    monkeypatch.setattr(discovery, "probe", probe)
    assert cli_flash.find_port(1, 115200) == "/dev/b"
    boards["/dev/c"] = 1
    with pytest.raises(UserError, match="2 devices of board host port.*/dev/b, /dev/c"):
        cli_flash.find_port(1, 115200)
    with pytest.raises(RuntimeFailure, match=r"no device of board .*\(3\).*/dev/a \(board 2\)"):
        cli_flash.find_port(3, 115200)
    assert bauds == {115200}  # --baud reaches the probe


# ---- against the simulator's flash file (the real bootloader)

def test_first_install_then_same_image_then_one_changed_byte(tmp_path, capsys, built, tapped):
    f = tmp_path / "board.flash"
    status, out, err = flash(capsys, BUILT, "--port", url(f), "--json")
    assert status == 0, err
    first = json.loads(out)
    n = first["sectors_total"]
    assert first["sectors_written"] == n > 0 and first["old_version"] is None and first["new_version"] == "0.1.0"
    assert "layout cannot be checked" in err  # a blank board's bootloader reports layout 0
    slot = f.read_bytes()[RECORD:]
    assert slot[:built.payload_size] == built.payload
    got = info(capsys, f)
    assert got["mode"] == "application" and got["info"]["firmware_version"] == built.firmware_version
    assert got["info"]["layout_id"] == f"{built.layout_id:08x}" and got["info"]["flags_decoded"]["bootloader_present"]

    # the same image: nothing erased or written, but verified and booted
    status, out, err = flash(capsys, BUILT, "--port", url(f), "--json")
    again = json.loads(out)
    assert status == 0 and (again["sectors_written"], again["sectors_skipped"], again["bytes_written"]) == (0, n, 0)
    kinds = tapped[-1].types
    assert "FLASH_ERASE" not in kinds and "FLASH_WRITE" not in kinds
    assert {"ENTER_BOOTLOADER", "UPDATE_BEGIN", "UPDATE_VERIFY", "BOOT"} <= set(kinds)
    assert again["old_version"] == again["new_version"] == "0.1.0"

    # one payload byte changed and a new version: exactly one sector written, 0.1.1 runs
    payload = bytearray(built.payload)
    payload[20000] ^= 0xFF  # in the second 16 KB sector
    new = variant(tmp_path, built, "v011.lpfw", version=0x000101, payload=bytes(payload))
    status, out, err = flash(capsys, new, "--port", url(f))
    assert status == 0, err
    assert f"firmware 0.1.0 -> 0.1.1" in out and ", 1 of " in out and f"16384 bytes in" in out
    assert tapped[-1].types.count("FLASH_ERASE") == 1
    assert info(capsys, f)["info"]["firmware_version"] == 0x000101
    assert f.read_bytes()[RECORD:][:len(payload)] == payload


@pytest.fixture
def installed(tmp_path, capsys, built):
    f = tmp_path / "board.flash"
    status, _, err = flash(capsys, BUILT, "--port", url(f))
    assert status == 0, err
    return f


@pytest.mark.parametrize("case", ["board", "layout", "truncated", "payload_crc", "address"])
def test_refusals_exit_2_with_one_line_and_the_device_keeps_its_firmware(tmp_path, capsys, built, installed, case):
    before = installed.read_bytes()
    if case == "board":
        path = variant(tmp_path, built, "b2.lpfw", board=2, load=0x0800C000, version=0x000102)
        words = "board STM32F405/407 (2)"
    elif case == "layout":
        path = variant(tmp_path, built, "other.lpfw", layout=0x0BADCAFE, version=0x000102)
        words = "--force"
    elif case == "address":
        path = variant(tmp_path, built, "addr.lpfw", load=0x4000, version=0x000102)
        words = "0x00004000"
    else:
        data = bytearray(variant(tmp_path, built, "v.lpfw", version=0x000102).read_bytes())
        if case == "truncated":
            data = data[:len(data) // 2]
            words = "truncated"
        else:
            data[-5] ^= 0x01
            words = "payload CRC mismatch"
        path = tmp_path / "bad.lpfw"
        path.write_bytes(bytes(data))
    status, out, err = flash(capsys, path, "--port", url(installed))
    assert status == 2 and out == ""
    assert words in one_error_line(err)
    assert installed.read_bytes() == before
    got = info(capsys, installed)
    assert got["mode"] == "application" and got["info"]["firmware_version"] == built.firmware_version


def test_force_flashes_an_image_for_another_layout(tmp_path, capsys, built, installed):
    path = variant(tmp_path, built, "other.lpfw", layout=0x0BADCAFE, version=0x000103)
    status, out, err = flash(capsys, path, "--port", url(installed), "--force", "--json")
    assert status == 0, err
    s = json.loads(out)
    assert s["forced"] and s["layout_id"] == "0badcafe" and s["device_layout_id"] == f"{built.layout_id:08x}"
    assert "--force" in err and s["new_version"] == "0.1.3"


def test_line_noise_still_flashes_correctly(tmp_path, capsys, built):
    f = tmp_path / "noisy.flash"
    status, out, err = flash(capsys, BUILT, "--port", url(f, "&ber=1e-5&seed=11"), "--json")
    assert status == 0, err
    s = json.loads(out)
    assert s["resends"] > 0 and s["line_errors"] > 0
    assert f.read_bytes()[RECORD:][:built.payload_size] == built.payload
    assert info(capsys, f)["info"]["firmware_version"] == built.firmware_version


def test_json_summary_shape(tmp_path, capsys, built):
    f = tmp_path / "j.flash"
    status, out, _ = flash(capsys, BUILT, "--port", url(f), "--json")
    assert status == 0 and out.count("\n") == 1
    s = json.loads(out)
    assert {"image", "port", "board_id", "board", "layout_id", "device_layout_id", "forced", "old_version",
            "new_version", "booted", "sectors_written", "sectors_skipped", "sectors_total", "bytes_written",
            "payload_size", "payload_crc", "seconds", "write_seconds", "wire_bytes", "window", "chunk_bytes",
            "resends", "line_errors"} == set(s)
    assert s["payload_crc"] == f"{zlib.crc32(built.payload):08x}" and s["port"] == url(f) and s["image"] == str(BUILT)
    assert s["booted"] is True and s["bytes_written"] == built.payload_size == s["payload_size"]
    assert s["board_id"] == 1 and s["layout_id"] == f"{built.layout_id:08x}" and s["device_layout_id"] == "00000000"
    assert s["wire_bytes"] > s["bytes_written"] and s["seconds"] >= s["write_seconds"] > 0


def test_the_bootloader_itself_refuses_an_update_for_another_board(tmp_path, built):
    """The device-side check, without the host's: UPDATE_BEGIN with a board-2 header -> WRONG_BOARD."""
    from latpanel.flash.update import Client, Link, Refused
    from latpanel.protocol.messages import UpdateBegin

    f = tmp_path / "blank.flash"
    port = cli_flash.open_port(url(f), 2_000_000)
    try:
        client = Client(Link(port, "sim"))
        boot = client.hello(lambda i: True, 3.0)
        assert boot.flags & 2  # a blank board comes up in its bootloader
        other = read_image(write_image(built.payload, 2, built.layout_id, 0x000200, 0x0800C000))
        with pytest.raises(Refused) as exc:
            client.request(UpdateBegin(other.header), "UPDATE_BEGIN", 1.0, 2)
        assert exc.value.code == ErrorCode.WRONG_BOARD
    finally:
        port.close()


def test_stream_and_info_on_a_board_in_its_bootloader(tmp_path, capsys):
    f = tmp_path / "blank.flash"
    status = main(["stream", "pattern:bars", "--port", url(f), "--layout", str(LAYOUT_FILE), "--frames", "2"])
    _, err = capsys.readouterr()
    assert status == 1
    assert "is in its bootloader (no valid application): flash firmware with latpanel flash" in one_error_line(err)
    status = main(["info", "--port", url(f)])
    out, _ = capsys.readouterr()
    assert status == 0 and out.startswith("bootloader on ") and "installed      none" in out


def _start_sim(flash_file):
    proc = subprocess.Popen([sys.executable, "-m", "latpanel", "sim", "--layout", str(LAYOUT_FILE),
                             "--flash-file", str(flash_file)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=ROOT)
    ready, _, _ = select.select([proc.stdout], [], [], 30)
    assert ready, "latpanel sim printed no pty path"
    return proc, proc.stdout.readline().strip()


def test_end_to_end_in_subprocesses_against_latpanel_sim(tmp_path, built):
    f = tmp_path / "pty.flash"
    proc, pty = _start_sim(f)
    try:
        cli = [sys.executable, "-m", "latpanel", "flash"]
        ok = subprocess.run([*cli, str(BUILT), "--port", pty], capture_output=True, text=True, timeout=120, cwd=ROOT)
        assert ok.returncode == 0, ok.stderr
        assert ok.stdout.startswith(f"flashed {BUILT}: firmware none -> 0.1.0") and ok.stdout.count("\n") == 1
        before = f.read_bytes()
        bad = variant(tmp_path, built, "b2.lpfw", board=2, load=0x0800C000)
        no = subprocess.run([*cli, str(bad), "--port", pty], capture_output=True, text=True, timeout=60, cwd=ROOT)
        assert no.returncode == 2 and no.stdout == ""
        assert no.stderr.count("\n") == 1 and "board STM32F405/407 (2)" in no.stderr
        assert f.read_bytes() == before

        # --no-boot: the verified image waits in the bootloader; info shows it, stream refuses
        stay = subprocess.run([*cli, str(BUILT), "--port", pty, "--no-boot"], capture_output=True, text=True,
                              timeout=60, cwd=ROOT)
        assert stay.returncode == 0 and "left in the bootloader (--no-boot)" in stay.stdout, stay.stderr
        shown = subprocess.run([sys.executable, "-m", "latpanel", "info", "--port", pty, "--json"],
                               capture_output=True, text=True, timeout=60, cwd=ROOT)
        got = json.loads(shown.stdout)
        assert got["mode"] == "bootloader" and got["stats"] is None
        assert got["slot"]["image_state"] == 1 and got["slot"]["image_version"] == "0.1.0"
        assert got["info"]["flags_decoded"] == {"bootloader_present": True, "in_bootloader": True}
        st = subprocess.run([sys.executable, "-m", "latpanel", "stream", "pattern:bars", "--port", pty, "--layout",
                             str(LAYOUT_FILE), "--frames", "2"], capture_output=True, text=True, timeout=60, cwd=ROOT)
        assert st.returncode == 1 and st.stderr.count("\n") == 1 and "is in its bootloader" in st.stderr
    finally:
        proc.terminate()
        proc.wait(10)
