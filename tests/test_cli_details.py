"""Small things a user reads: info's version text and --port auto, the ports table's header, layout
check's warnings, the README's list of `lattice search --json` keys, --snapshot-every's names."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from latpanel.cli import main
from latpanel.stream import discovery
from own_ports import only_own_simulators, start_sim

ROOT = Path(__file__).resolve().parents[1]
HEX256 = ROOT / "hw_layouts" / "hex256.json"


@pytest.fixture
def own_sim(monkeypatch):
    """A `latpanel sim` pty of this test's own; discovery sees it and nothing else on the machine
    (other simulators may be running: other tests, another clone's test run)."""
    proc, pty = start_sim(HEX256)
    try:
        assert pty.startswith("/dev/"), pty
        only_own_simulators(monkeypatch, pty)
        yield pty
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_info_json_gives_the_firmware_version_as_text_and_port_auto_finds_the_one_panel(capsys, own_sim):
    assert main(["info", "--port", "auto", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["port"] == own_sim
    version = out["info"]["firmware_version"]
    # protocol/SPEC.md, INFO: firmware_version = (major << 16) | (minor << 8) | patch
    assert out["info"]["firmware_version_text"] == f"{version >> 16}.{version >> 8 & 255}.{version & 255}"


def test_info_port_auto_refuses_when_no_device_answers(capsys, monkeypatch):
    for name in ("serial_ports", "hid_devices", "sim_ptys", "usb_devices", "sim_usbip_devices"):
        monkeypatch.setattr(discovery, name, lambda: [])
    assert main(["info", "--port", "auto"]) == 1  # nothing there: a failure, not bad input
    assert "no device answered" in capsys.readouterr().err


def test_ports_prints_a_header_row_over_its_columns(capsys, own_sim):
    assert main(["ports"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:4] == ["PORT", "KIND", "VID:PID", "SERIAL"]
    row = next(line for line in lines if line.startswith(own_sim))
    assert row.index("serial") == lines[0].index("KIND")  # the columns line up under their names


def _layout_with(tmp_path, **changes):
    doc = json.loads(HEX256.read_text())
    if "budget_ma" in changes:
        doc["power"]["budget_ma"] = changes["budget_ma"]
    if "g" in changes:
        doc["module"]["lattice"]["g"] = changes["g"]
    path = tmp_path / "l.json"
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("changes, key, expect", [
    ({"budget_ma": 50}, "power.budget_ma", True),  # 960 mA full white: 5 % brightness
    ({"budget_ma": 200}, "power.budget_ma", False),  # 21 %: dim but meant, no warning
    ({"g": [1, 1]}, "module.lattice.g", True),  # all points on the diagonal
    ({}, None, False),
])
def test_layout_check_warns_on_a_starved_budget_and_a_far_from_hexagonal_lattice(capsys, tmp_path, changes, key,
                                                                                  expect):
    path = _layout_with(tmp_path, **changes)
    assert main(["layout", "check", str(path), "--json"]) == 0
    warnings = json.loads(capsys.readouterr().out)["warnings"]
    assert any(w.startswith(key) for w in warnings) == expect if key else warnings == []
    assert main(["layout", "check", str(path)]) == 0
    text = capsys.readouterr().out
    assert ("warning" in text) == bool(warnings)


def _packages_overlap_brute_force(doc, pw, ph) -> bool:
    """Any two LEDs of a module (on the torus, as modules tile) whose pw x ph boxes overlap."""
    import numpy as np

    n = doc["module"]["cells"]
    (g1, g2), (w, h) = doc["module"]["lattice"]["g"], doc["module"]["size_mm"]
    i = np.arange(n)
    x, y = (i * g1 % n) * w / n, (i * g2 % n) * h / n
    dx, dy = np.abs(x[1:] - x[0]), np.abs(y[1:] - y[0])  # from LED 0: the lattice looks the same from each
    dx, dy = np.minimum(dx, w - dx), np.minimum(dy, h - dy)
    return bool(((dx < pw) & (dy < ph)).any())


@pytest.mark.parametrize("package", [(2, 2), (5.7, 8.7), (5.6, 8.8), (5.7, 8.8), (8.7, 8.7), (8.8, 8.8), (11, 1),
                                     (1, 11), (10.5, 10.5)])
def test_layout_check_warns_when_led_packages_would_overlap(capsys, tmp_path, package):
    doc = json.loads(HEX256.read_text())
    doc["led"]["package_mm"] = list(package)
    path = tmp_path / "l.json"
    path.write_text(json.dumps(doc))
    assert main(["layout", "check", str(path), "--json"]) == 0
    warned = any(w.startswith("led.package_mm") for w in json.loads(capsys.readouterr().out)["warnings"])
    assert warned == _packages_overlap_brute_force(doc, *package)


def test_layout_check_warns_on_leds_closer_than_any_package(capsys, tmp_path):
    doc = json.loads(HEX256.read_text())
    del doc["led"]
    doc["module"]["size_mm"] = [8, 8]  # 256 LEDs, 0.52 mm apart
    path = tmp_path / "l.json"
    path.write_text(json.dumps(doc))
    assert main(["layout", "check", str(path), "--json"]) == 0
    assert any(w.startswith("module.size_mm") for w in json.loads(capsys.readouterr().out)["warnings"])


def test_the_readme_lists_the_keys_lattice_search_prints(capsys):
    readme = (ROOT / "README.md").read_text()
    paragraph = readme[readme.index("JSON keys:"):]
    paragraph = paragraph[:paragraph.index("\n\n")]
    listed = set(re.findall(r"`([a-z_0-9]+)`", paragraph))
    assert main(["lattice", "search", "--cells", "64", "--json"]) == 0
    assert listed == set(json.loads(capsys.readouterr().out))


def test_snapshot_every_names_its_pictures_as_its_help_says(tmp_path):
    from latpanel.cli import build_parser

    sim = next(a for a in build_parser()._actions if a.dest == "group").choices["sim"]
    help_text = next(a for a in sim._actions if "--snapshot-every" in a.option_strings).help
    assert "refresh index" in help_text and "FILE-RRRRRR.png" in help_text
    snap = tmp_path / "p.png"
    run = subprocess.run([sys.executable, "-m", "latpanel", "sim", "--layout", str(HEX256), "--duration", "0.05",
                          "--speed", "0", "--snapshot", str(snap), "--snapshot-every", "7"],
                         capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    names = sorted(p.name for p in tmp_path.glob("p-*.png"))
    assert names and all(re.fullmatch(r"p-\d{6}\.png", n) and int(n[2:8]) % 7 == 0 for n in names)
