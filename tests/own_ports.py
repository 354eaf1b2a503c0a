"""Discovery in tests sees only the test's own simulators: other `latpanel sim` processes may be
running on the machine (other tests, another clone's test run, a user's), and real serial or HID
devices may be plugged in."""
from latpanel.stream import discovery


def only_own_simulators(monkeypatch, *ptys: str) -> None:
    """--port auto and `latpanel ports` (in-process) see the given ptys of this test's own `latpanel
    sim` processes, still found by the real /proc scan, and nothing else."""
    real = discovery.sim_ptys
    monkeypatch.setattr(discovery, "serial_ports", lambda: [])
    monkeypatch.setattr(discovery, "hid_devices", lambda: [])
    monkeypatch.setattr(discovery, "sim_ptys", lambda: [p for p in real() if p["port"] in ptys])
