"""Discovery in tests sees only the test's own simulators: other `latpanel sim` processes may be
running on the machine (other tests, another clone's test run, a user's), and real serial or HID
devices may be plugged in."""
import select
import subprocess
import sys
from pathlib import Path

from latpanel.stream import discovery

ROOT = Path(__file__).resolve().parent.parent


def only_own_simulators(monkeypatch, *ptys: str) -> None:
    """--port auto and `latpanel ports` (in-process) see the given ptys of this test's own `latpanel
    sim` processes, still found by the real /proc scan, and nothing else."""
    real = discovery.sim_ptys
    monkeypatch.setattr(discovery, "serial_ports", lambda: [])
    monkeypatch.setattr(discovery, "hid_devices", lambda: [])
    monkeypatch.setattr(discovery, "sim_ptys", lambda: [p for p in real() if p["port"] in ptys])


def start_sim(layout, *extra: str) -> tuple[subprocess.Popen, str]:
    """A `latpanel sim` process of this test's own and the pty path it prints first."""
    proc = subprocess.Popen([sys.executable, "-m", "latpanel", "sim", "--layout", str(layout), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    ready, _, _ = select.select([proc.stdout], [], [], 60)
    assert ready, "no pty path from latpanel sim within 60 s"
    return proc, proc.stdout.readline().strip()
