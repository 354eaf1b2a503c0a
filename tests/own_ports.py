"""Discovery in tests sees only the test's own simulators: other `latpanel sim` processes may be
running on the machine (other tests, another clone's test run, a user's), and real serial or HID
devices may be plugged in."""
import select
import subprocess
import sys
from pathlib import Path

from latpanel.stream import discovery

ROOT = Path(__file__).resolve().parent.parent
# the real scans, taken before any test patches them (a test may narrow its view twice)
REAL_SIM_PTYS, REAL_SIM_USBIP = discovery.sim_ptys, discovery.sim_usbip_devices


def only_own_simulators(monkeypatch, *ports: str) -> None:
    """--port auto and `latpanel ports` (in-process) see the given ports of this test's own `latpanel
    sim` processes (ptys, and the usbip:// URLs of `--usbip` ones), still found by the real /proc
    scans, and nothing else (no serial port, HID or USB device of the machine)."""
    real_ptys, real_usbip = REAL_SIM_PTYS, REAL_SIM_USBIP
    monkeypatch.setattr(discovery, "serial_ports", lambda: [])
    monkeypatch.setattr(discovery, "hid_devices", lambda: [])
    monkeypatch.setattr(discovery, "usb_devices", lambda: [])
    monkeypatch.setattr(discovery, "sim_ptys", lambda: [p for p in real_ptys() if p["port"] in ports])
    monkeypatch.setattr(discovery, "sim_usbip_devices", lambda: [p for p in real_usbip() if p["port"] in ports])


def start_sim(layout, *extra: str) -> tuple[subprocess.Popen, str]:
    """A `latpanel sim` process of this test's own and the pty path it prints first."""
    proc = subprocess.Popen([sys.executable, "-m", "latpanel", "sim", "--layout", str(layout), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    ready, _, _ = select.select([proc.stdout], [], [], 60)
    assert ready, "no pty path from latpanel sim within 60 s"
    return proc, proc.stdout.readline().strip()
