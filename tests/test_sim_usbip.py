"""`latpanel sim --usbip`: the simulated board's USB device (the firmware's USB core compiled into the
simulator) served over USB/IP, end to end through the commands' `usbip://` ports: info and stream
on each of the three interfaces, flash through the bootloader's resets (each one drops the device
off the bus, and the tool imports it again), the server killed and started again under a running
stream, the device list read by Debian's `usbip` tool. Every server listens on a free port.

What is checked against something the code under test did not compute: the picture on the
simulated LEDs against the colour asked for on the command line; the layout id against the
layout file's; the device list against the kernel project's own client."""
from __future__ import annotations

import json
import os
import select
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from latpanel.cli import main
from latpanel.layout.load import load_layout
from latpanel.sim import usbip_export
from latpanel.sim.runner import SimRunner

from own_ports import ROOT, start_sim

HEX256 = ROOT / "hw_layouts" / "hex256.json"
QUAD1024 = ROOT / "hw_layouts" / "quad1024.json"
TOL = 3  # the CIE table's rounding at 8 bits, read back through its inverse


@pytest.fixture(scope="module")
def exported():
    """A hex256 board in this process, its USB device on a USB/IP server: (runner, URL)."""
    runner = SimRunner(str(HEX256), speed=1.0)
    server, url = usbip_export.start(runner, "127.0.0.1:0")
    runner.start()
    try:
        yield runner, url
    finally:
        server.close()
        runner.close()


def run_cli(capsys, *argv):
    status = main([*map(str, argv)])
    out, err = capsys.readouterr()
    return status, out, err


@pytest.mark.parametrize("interface", ["cdc", "bulk", "hid"])
def test_info_on_each_interface(exported, capsys, interface):
    _, url = exported
    status, out, err = run_cli(capsys, "info", "--port", f"{url}?interface={interface}", "--json")
    assert status == 0, err
    got = json.loads(out)
    assert got["mode"] == "application"
    assert got["info"]["layout_id"] == load_layout(str(HEX256)).layout_id
    assert got["info"]["board_id"] == 1 and got["stats"] is not None


# bright colours: at 8 bits the dark end of the CIE table is coarser than TOL
@pytest.mark.parametrize("interface, colour", [("cdc", (0x60, 0xA0, 0xE0)), ("bulk", (0xC0, 0x70, 0x90)),
                                               ("hid", (0x80, 0xF0, 0x60))])
def test_a_picture_streamed_on_each_interface_is_on_the_leds(exported, capsys, interface, colour):
    runner, url = exported
    hexcolour = "".join(f"{c:02x}" for c in colour)
    status, out, err = run_cli(capsys, "stream", f"pattern:solid:{hexcolour}", "--port", f"{url}?interface={interface}",
                               "--layout", HEX256, "--keep", "--json")
    assert status == 0, err
    summary = json.loads(out)
    assert summary["frames_shown"] >= 1 and summary["naks"] == {}
    with runner.reading() as panel:
        shown = panel.perceived_uint8().astype(int)
    assert np.abs(shown - np.array(colour)).max() <= TOL


USBIP = shutil.which("usbip") or shutil.which("usbip", path="/usr/sbin:/sbin")


@pytest.mark.skipif(USBIP is None and os.environ.get("CI") != "true", reason="usbip not installed")
def test_debians_usbip_lists_the_firmwares_device(exported):
    from test_usbip_tool import entries, usbip_list

    _, url = exported
    port = int(url.split("//", 1)[1].split("/", 1)[0].rsplit(":", 1)[1])
    found = entries(usbip_list(port))
    assert list(found) == ["1-1"]
    lines = found["1-1"]
    assert lines[0].endswith("(1209:4c50)") and lines[2].endswith("(ef/02/01)"), lines
    classes = [line.rsplit("(", 1)[1].rstrip(")") for line in lines[3:]]
    # 02/02/00: CDC ACM with no AT command protocol, which Linux cdc-acm binds (USB_CDC_PROTO_NONE)
    assert classes == ["02/02/00", "0a/00/00", "ff/00/00", "03/00/00"], lines


# ---- subprocesses: `latpanel sim --usbip` as a user starts it

def wait_line(stream, text: str, timeout: float = 60.0) -> str:
    """The first line of a process's text stream that contains text (its earlier lines are read)."""
    deadline = time.monotonic() + timeout
    seen = []
    while time.monotonic() < deadline:
        ready, _, _ = select.select([stream], [], [], max(0.0, deadline - time.monotonic()))
        if not ready:
            break
        line = stream.readline()
        if not line:
            break
        seen.append(line)
        if text in line:
            return line
    pytest.fail(f"no line with {text!r} within {timeout} s; got {seen}")


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def cli(*argv, timeout=120):
    return subprocess.run([sys.executable, "-m", "latpanel", *map(str, argv)], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


@pytest.fixture(scope="module")
def host_image():
    from firmware_build import build_root, make_firmware

    make_firmware("host", QUAD1024.relative_to(ROOT))
    return build_root() / "firmware" / "host-quad1024" / "latpanel.lpfw"


def test_flash_over_usb_through_the_bootloaders_resets(tmp_path, host_image):
    proc, url = start_sim(QUAD1024, "--flash-file", tmp_path / "board.flash", "--usbip", "127.0.0.1:0")
    try:
        assert url.startswith("usbip://127.0.0.1:") and url.endswith("/1-1"), url
        first = cli("flash", host_image, "--port", url)
        assert first.returncode == 0, first.stderr
        assert first.stdout.startswith(f"flashed {host_image}: firmware none -> 0.1.0"), first.stdout
        shown = cli("info", "--port", url, "--json")
        assert json.loads(shown.stdout)["mode"] == "application", shown.stderr
        # application -> ENTER_BOOTLOADER -> bootloader -> BOOT -> application: two resets, each a
        # new device on the bus; over HID this time
        again = cli("flash", host_image, "--port", f"{url}?interface=hid")
        assert again.returncode == 0, again.stderr
        assert "firmware 0.1.0 -> 0.1.0" in again.stdout and "0 of 4 sectors written" in again.stdout
        assert json.loads(cli("info", "--port", url, "--json").stdout)["mode"] == "application"
    finally:
        stop(proc)


def frames_shown(runner) -> int:
    with runner.reading() as panel:
        return panel.stats()["frames_shown"]


def wait_for(what, check, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not check():
        if time.monotonic() > deadline:
            pytest.fail(f"{what}: not within {timeout} s")
        time.sleep(0.05)


def test_stream_reconnects_when_the_server_goes_away_and_comes_back():
    """The board (its server and simulator) goes away mid-stream, a new one comes up on the same
    address: the running `latpanel stream` notices, reconnects and streams on to the new board."""
    a = SimRunner(str(HEX256), speed=1.0)
    server, url = usbip_export.start(a, "127.0.0.1:0")
    a.start()
    b = b_server = stream = None
    try:
        stream = subprocess.Popen([sys.executable, "-m", "latpanel", "stream", "pattern:walk", "--port", url,
                                   "--layout", str(HEX256), "--fps", "30", "--json"],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        wait_for("frames on the first board", lambda: frames_shown(a) >= 3)
        server.close()  # unplugged: every connection dropped, nothing answers on the address
        a.close()
        wait_line(stream.stderr, "reconnecting")
        b = SimRunner(str(HEX256), speed=1.0)
        b_server, again = usbip_export.start(b, url.split("//", 1)[1].split("/", 1)[0])
        b.start()
        assert again == url
        wait_for("frames on the second board", lambda: frames_shown(b) >= 3)
        wait_line(stream.stderr, "reconnected")
        stream.send_signal(signal.SIGINT)
        out, _ = stream.communicate(timeout=60)
        summary = json.loads(out)
        assert stream.returncode == 130 and summary["reconnects"] == 1, summary
    finally:
        if stream is not None:
            stop(stream)
        for x in (server, a, b_server, b):
            if x is not None:
                x.close()


def test_port_auto_finds_simulated_usb_boards_by_layout_id_and_refuses_two(monkeypatch, capsys):
    """Two `latpanel sim --usbip` boards of different layouts: `ports` lists both with their layout
    ids (found through /proc, as their ptys are), --port auto streams to the one of the layout;
    a second board of that layout makes it ambiguous: exit 2, nothing streamed."""
    from own_ports import only_own_simulators

    procs = []
    try:
        hexa, hex_url = start_sim(HEX256, "--usbip", "127.0.0.1:0")
        procs.append(hexa)
        quad, quad_url = start_sim(QUAD1024, "--usbip", "127.0.0.1:0")
        procs.append(quad)
        only_own_simulators(monkeypatch, hex_url, quad_url)
        assert main(["ports", "--json", "--timeout", "5"]) == 0  # a busy machine: no probe runs short
        listed = {p["port"]: p for p in json.loads(capsys.readouterr().out)}
        assert listed[hex_url]["layout_id"] == load_layout(str(HEX256)).layout_id
        assert listed[quad_url]["layout_id"] == load_layout(str(QUAD1024)).layout_id

        status, _, err = run_cli(capsys, "stream", "pattern:bars", "--port", "auto", "--layout", QUAD1024,
                                 "--frames", "1", "--keep")
        assert status == 0, err
        got = {u: json.loads(cli("info", "--port", u, "--json").stdout)["stats"]["frames_received"]
               for u in (hex_url, quad_url)}
        assert got[quad_url] >= 1 and got[hex_url] == 0, got

        second, second_url = start_sim(QUAD1024, "--usbip", "127.0.0.1:0")
        procs.append(second)
        only_own_simulators(monkeypatch, hex_url, quad_url, second_url)
        status, _, err = run_cli(capsys, "stream", "pattern:bars", "--port", "auto", "--layout", QUAD1024,
                                 "--frames", "1")
        assert status == 2 and "2 panels have layout id" in err, err
        assert json.loads(cli("info", "--port", second_url, "--json").stdout)["stats"]["frames_received"] == 0
    finally:
        for p in procs:
            stop(p)


def test_the_emulated_stm32f4_serves_its_firmwares_usb_device():
    """`latpanel sim --board stm32f4 --usbip`: the STM32F4 binary's own OTG_FS driver on the
    emulator's OTG_FS model is the device; CDC + HID (OTG_FS has no endpoint for the vendor
    interface), the board id the chip's, the layout id the layout file's."""
    from firmware_build import make_firmware

    folder, _ = make_firmware("stm32f4", HEX256.relative_to(ROOT))
    proc, url = start_sim(HEX256, "--board", "stm32f4", "--image", folder / "latpanel-full.bin", "--usbip",
                          "127.0.0.1:0")
    try:
        for interface in ("cdc", "hid"):
            shown = cli("info", "--port", f"{url}?interface={interface}", "--json")
            assert shown.returncode == 0, shown.stderr
            got = json.loads(shown.stdout)["info"]
            assert got["board_id"] == 2 and got["layout_id"] == load_layout(str(HEX256)).layout_id
        bulk = cli("info", "--port", f"{url}?interface=bulk")
        assert bulk.returncode == 1 and "no vendor interface" in bulk.stderr
    finally:
        stop(proc)
