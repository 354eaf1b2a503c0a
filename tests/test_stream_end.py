"""How a `latpanel stream` run ends: a still picture is sent once
and kept lit; --duration and Ctrl-C end a run also while it reconnects, and the summary comes on
every end, before the error line; link utilisation is against the link's real rate, or none; the
exit statuses (2 bad input, 1 runtime failure, 130 Ctrl-C); a --brightness does not outlive its
stream unless --keep. Against the simulator (sim:// URLs, a SimRunner that outlives the run, or a
`latpanel sim` process); the assertions are on counts, ends and statuses, never on times."""
import _thread
import json
import os
import select
import signal
import subprocess
import sys
import threading
import time

import cv2
import numpy as np
import pytest
from own_ports import start_sim
from test_stream_support import HEX256, QUAD1024, ROOT, TOL, RunnerTransport, resampler

import latpanel.stream.transport as transport_mod
from latpanel.cli import main
from latpanel.layout.load import load_layout
from latpanel.protocol import wire
from latpanel.protocol.messages import SetBrightness
from latpanel.sim.link import LinkConfig
from latpanel.sim.runner import SimRunner
from latpanel.stream.session import DeviceGone, Session
from latpanel.stream.transport import PortUnavailable

CLI = [sys.executable, "-m", "latpanel"]
LAYOUT = load_layout(str(HEX256))
URL = f"sim://{HEX256}?baud=2000000"
GUARD = ["--duration", "10"]  # a run that should end by itself ends anyway, as a failure (its "end" says so)


@pytest.fixture(autouse=True)
def _resampler(monkeypatch):
    import latpanel.stream.pipeline as pipeline

    monkeypatch.setattr(pipeline, "resampler_class", resampler)


@pytest.fixture
def panel(monkeypatch):
    """One simulated panel for the whole test (it outlives each run, unlike a sim:// URL's): every
    transport `latpanel stream` opens goes to it; while it is unplugged the transport is gone and
    opening fails (a device that went away). state["opened"] counts the opens."""
    runner = SimRunner(str(HEX256), LinkConfig(baud=2_000_000)).start()
    state = {"runner": runner, "opened": 0}

    def opener(port, baud=2_000_000):
        state["opened"] += 1
        if not runner.link.connected:
            raise PortUnavailable(f"cannot open {port}: no such device")
        return RunnerTransport(runner)

    monkeypatch.setattr(transport_mod, "open_transport", opener)
    yield state
    runner.close()


def run(capsys, *argv):
    """main(["stream", *argv, "--json"]) -> (status, summary or None, stderr lines)."""
    rc = main(["stream", *argv, "--json"])
    cap = capsys.readouterr()
    return rc, (json.loads(cap.out) if cap.out.strip() else None), cap.err.strip().splitlines()


def brightness_at_refreshes(runner):
    seen = []
    runner.add_observer(lambda r, i, fid: seen.append(r.panel.stats()["brightness"]))
    return seen


# ---- 4: a still picture is sent once

@pytest.fixture
def picture(tmp_path):
    path = tmp_path / "still.png"
    img = np.zeros((60, 90, 3), np.uint8)
    img[:, :45] = (0, 0, 255)  # BGR: red on the left, green on the right
    img[:, 45:] = (0, 255, 0)
    cv2.imwrite(str(path), img)
    return str(path)


@pytest.mark.parametrize("source", ["FILE", "pattern:bars", "pattern:gradient", "pattern:checkerboard",
                                    "pattern:zoneplate", "pattern:solid:ff8000"])
def test_a_still_picture_with_keep_is_sent_once_and_the_run_ends_once_it_is_shown(panel, capsys, picture, tmp_path,
                                                                                  source):
    dump = tmp_path / "sent.npy"
    source = picture if source == "FILE" else source
    rc, s, err = run(capsys, source, "--port", URL, "--layout", str(HEX256), "--keep", "--fps", "60",
                     "--dump", str(dump), *GUARD)
    assert rc == 0, err
    assert s["frames_submitted"] == 1 and s["exit_frames"] == 0
    assert s["frames_sent"] == 1 + s["keepalives"]  # once, and resent only by the keep-alive
    assert s["end"] == "shown" and s["frames_shown"] >= 1
    sent = np.load(dump)
    assert sent.shape == (1, 256, 3)
    time.sleep(0.05)  # a refresh or two of the panel, which the run left lit
    assert np.abs(panel["runner"].panel.perceived_uint8().astype(int) - sent[0]).max() <= TOL


def test_a_still_picture_without_keep_stays_lit_by_the_keep_alive_until_duration_then_black(panel, capsys):
    rc, s, err = run(capsys, "pattern:solid:204060", "--port", URL, "--layout", str(HEX256), "--duration", "2.5")
    assert rc == 0, err
    assert s["frames_submitted"] == 1 and s["exit_frames"] == 1
    assert s["end"] == "duration"
    assert s["keepalives"] >= 1  # the session's keep-alive (once a second), not --fps, kept it lit
    assert s["frames_sent"] == 1 + s["keepalives"] + s["exit_frames"]
    time.sleep(0.05)
    assert panel["runner"].panel.perceived_uint8().max() == 0


def test_a_still_picture_without_keep_ends_at_ctrl_c_with_the_summary_and_130(panel, capsys):
    ctrl_c = threading.Timer(1.5, _thread.interrupt_main)  # Ctrl-C, as SIGINT gives it to the main thread
    ctrl_c.start()
    try:
        rc, s, err = run(capsys, "pattern:checkerboard", "--port", URL, "--layout", str(HEX256), "--duration", "20")
    finally:
        ctrl_c.cancel()  # a run that ended by itself must not be interrupted later, elsewhere
    assert s["end"] != "duration", "Ctrl-C did not end it"
    assert s["frames_submitted"] == 1 and s["exit_frames"] == 1 and s["frames_shown"] >= 1
    assert rc == 130 and err[-1] == "latpanel: interrupted"
    assert s["end"] == "interrupted" and s["interrupted"]
    time.sleep(0.05)
    assert panel["runner"].panel.perceived_uint8().max() == 0


def test_a_still_picture_with_frames_ends_once_shown_and_then_shows_black(panel, capsys):
    rc, s, err = run(capsys, "pattern:bars", "--port", URL, "--layout", str(HEX256), "--frames", "5")
    assert rc == 0, err
    assert s["frames_submitted"] == 1 and s["exit_frames"] == 1
    assert s["end"] == "shown"


# ---- 5: --duration and Ctrl-C while reconnecting; the summary on every end

def test_duration_ends_a_run_that_is_reconnecting_with_the_summary_first_then_exit_1(panel, capsys):
    runner = panel["runner"]
    threading.Timer(0.5, runner.disconnect).start()  # unplugged for good
    rc, s, err = run(capsys, "pattern:walk", "--port", URL, "--layout", str(HEX256), "--fps", "50",
                     "--duration", "2")
    assert rc == 1, err
    assert s is not None, "no summary"
    assert s["end"] == "device gone" and s["frames_acked"] >= 1
    assert "had not come back when the run ended" in s["error"]  # the run's end, not the 30 s timeout
    assert panel["opened"] >= 3  # it did try again meanwhile
    assert err[0] == "latpanel: the device went away: reconnecting"  # not silent while it waits
    assert err[-1] == f"latpanel: error: {s['error']}"


def test_reconnecting_stops_at_the_sessions_deadline_and_tells_on_wait():
    runner = SimRunner(str(HEX256), LinkConfig(baud=2_000_000)).start()

    def opener():
        if not runner.link.connected:
            raise PortUnavailable("no such device")
        return RunnerTransport(runner)

    s = Session(opener, LAYOUT.layout_id, 256, reconnect_timeout=3600.0, backoff=(0.02, 0.1))
    waits = []
    s.on_wait = lambda session: waits.append(session.away_since)
    outcome = []

    def work():
        try:
            s.open()
            s.deadline = time.monotonic() + 0.8
            s.submit(np.full((256, 3), 50, np.uint8))
            s.pump(time.monotonic() + 0.2)
            runner.disconnect()
            s.pump(time.monotonic() + 3600.0)
        except DeviceGone as exc:
            outcome.append(str(exc))

    try:
        t = threading.Thread(target=work, daemon=True)
        t.start()
        t.join(120)  # a guard only: without the deadline it would wait for its hour
        assert not t.is_alive(), "reconnecting went on past the run's deadline"
    finally:
        runner.close()
    assert len(outcome) == 1 and "had not come back when the run ended" in outcome[0]
    assert waits and all(a is not None for a in waits) and s.away_since is None


@pytest.fixture
def sim_process():
    proc, path = start_sim(HEX256)
    yield proc, path
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=30)


def _stream_until_connected(pty, *extra):
    """A `latpanel stream` process on pty, returned once it holds the pty open (then streaming)."""
    proc = subprocess.Popen([*CLI, "stream", "pattern:walk", "--port", pty, "--layout", str(HEX256), "--fps", "30",
                             "--json", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    for _ in range(600):
        try:
            if any(os.readlink(f"/proc/{proc.pid}/fd/{fd}") == pty for fd in os.listdir(f"/proc/{proc.pid}/fd")):
                time.sleep(0.5)  # the handshake and a few frames
                return proc
        except OSError:
            pass
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    proc.kill()
    raise AssertionError("the stream never opened the pty")


def test_killed_simulator_and_duration_the_issue_s_case(sim_process):
    sim, pty = sim_process
    proc = _stream_until_connected(pty, "--duration", "3")
    sim.kill()  # the simulator dies: its pty goes away
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    s = json.loads(out)
    assert s["end"] == "device gone" and s["frames_acked"] >= 1 and not s["interrupted"]
    lines = err.strip().splitlines()
    assert "latpanel: the device went away: reconnecting" in lines
    assert lines[-1].startswith("latpanel: error: the device went away and had not come back when the run ended")


def test_ctrl_c_while_reconnecting_prints_the_summary_and_exits_130(sim_process):
    sim, pty = sim_process
    proc = _stream_until_connected(pty)
    sim.kill()
    line = ""
    while "reconnecting" not in line:  # the stream says so on stderr (not a terminal)
        ready, _, _ = select.select([proc.stderr], [], [], 60)
        assert ready, "no word of reconnecting"
        line = proc.stderr.readline()
        assert line, "the stream ended instead of reconnecting"
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    s = json.loads(out)
    assert s["end"] == "interrupted" and s["interrupted"] and s["error"] is None
    assert err.strip().splitlines()[-1] == "latpanel: interrupted"


# ---- 6: link utilisation against the link's real rate, or none

@pytest.mark.parametrize("argv", [
    ["pattern:walk", "--frames", "1"],              # a frame, and the black frame after it
    ["pattern:bars", "--keep", *GUARD],             # a still picture, ends when shown
    ["pattern:walk", "--fps", "200", "--duration", "1.5"],  # more than the link carries
])
def test_utilisation_over_a_paced_sim_link_never_exceeds_its_rate(capsys, argv):
    rc, s, err = run(capsys, *argv, "--port", f"sim://{HEX256}?baud=115200", "--layout", str(HEX256),
                     "--baud", "4000000")  # --baud does not pace a simulator: the URL's baud does
    assert rc == 0, err
    assert 0 < s["link_utilization"] <= 1.05  # 5 %: the simulator's virtual time against wall time
    assert s["link_rate_bytes_per_s"] == 11_520 and s["link_rate_from"] == "sim:// baud"  # 115200 / 10 (8N1)
    if "200" in argv:
        assert s["link_utilization"] > 0.5 and s["frames_dropped"] > 0  # it was the bottleneck


def test_an_unpaced_simulator_reports_no_utilisation(capsys):
    rc, s, err = run(capsys, "pattern:walk", "--frames", "5", "--port", f"sim://{HEX256}", "--layout", str(HEX256))
    assert rc == 0, err
    assert s["link_utilization"] is None
    assert s["link_rate_bytes_per_s"] is None and s["link_rate_from"] is None
    assert s["link_rate_unknown"] == "an unpaced simulator"
    from latpanel.cli.stream import summary_text

    assert "link rate unknown (an unpaced simulator)" in summary_text(s)


def test_which_rate_each_kind_of_port_has():
    from latpanel.cli.stream import _link_rate

    master, slave = os.openpty()
    try:
        pty = _link_rate(os.ttyname(slave), 2_000_000)
    finally:
        os.close(master)
        os.close(slave)
    assert pty[:2] == (None, None) and "pty" in pty[2]
    assert _link_rate(f"sim://{HEX256}?baud=4000000", 2_000_000)[:2] == (400_000, "sim:// baud")
    assert _link_rate(f"sim://{HEX256}", 2_000_000)[:2] == (None, None)
    assert _link_rate("/dev/ttyUSB7", 921_600)[:2] == (92_160, "--baud")  # a serial device: what we set
    assert _link_rate("hid:1209:4c50", 2_000_000)[:2] == (None, None)
    assert _link_rate("socket://localhost:7000", 2_000_000)[:2] == (None, None)


def test_summary_text_says_which_rate():
    from latpanel.cli.stream import summary_text

    s = {"frames_submitted": 1, "frames_sent": 1, "keepalives": 0, "exit_frames": 0, "frames_acked": 1,
         "frames_shown": 1, "frames_dropped": 0, "frames_naked": 0, "frames_unanswered": 0, "fps": 1.0,
         "elapsed_s": 1.0, "latency_ms": {"p50": None, "p99": None}, "naks": {}, "reconnects": 0,
         "link_utilization": 0.63, "link_rate_bytes_per_s": 200_000.0, "link_rate_from": "sim:// baud",
         "link_rate_unknown": None, "end": "shown"}
    assert "link 63 % of 200000 B/s (sim:// baud)" in summary_text(s)
    s.update(link_utilization=None, link_rate_bytes_per_s=None, link_rate_from=None,
             link_rate_unknown="a pty: its other end sets the rate")
    assert "link rate unknown (a pty: its other end sets the rate)" in summary_text(s)


# ---- 7: exit statuses

def _status(capsys, argv):
    rc = main(["stream", *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("latpanel: error: "), err
    return rc


@pytest.mark.parametrize("argv, status", [
    (["--port", "/dev/ttyNOPE3"], 1),                                   # the port cannot be opened
    (["--port", "loop://", "--timeout", "0.3"], 1),                     # what answers is our own echo
    (["--port", f"sim://{QUAD1024}"], 2),                               # another layout id
    (["--port", f"sim://{QUAD1024}", "--force"], 2),                    # forced, but another cell count
    (["--port", f"sim://{HEX256}?colour=red"], 2),                      # a malformed URL
    (["--port", f"sim://{ROOT}/hw_layouts/nope.json"], 2),              # a URL naming no layout file
    (["--port", "hid:12zz:1"], 2),                                      # no VID:PID in hex
    (["--port", "usb:1209"], 2),
])
def test_exit_status_rule(capsys, argv, status):
    assert _status(capsys, ["pattern:bars", "--layout", str(HEX256), *argv]) == status


def test_no_answer_is_1(capsys):
    master, slave = os.openpty()
    try:
        assert _status(capsys, ["pattern:bars", "--layout", str(HEX256), "--port", os.ttyname(slave),
                                "--timeout", "0.3"]) == 1
    finally:
        os.close(master)
        os.close(slave)


# ---- 9a: --brightness does not outlive its stream, unless --keep

def _set_brightness(runner, value):
    runner.write(b"\x00" + wire(SetBrightness(value), 0))
    for _ in range(500):
        if runner.panel.stats()["brightness"] == value:
            return
        time.sleep(0.01)
    raise AssertionError("the panel did not take the brightness")


def test_brightness_is_set_back_at_the_end_and_the_next_stream_does_not_inherit_it(panel, capsys):
    runner = panel["runner"]
    assert runner.panel.stats()["brightness"] == 255  # the simulator's power-on value
    _set_brightness(runner, 100)  # what the panel had before (another host, an earlier run)
    during = brightness_at_refreshes(runner)
    rc, s, err = run(capsys, "pattern:walk", "--frames", "5", "--port", URL, "--layout", str(HEX256),
                     "--brightness", "40")
    assert rc == 0, err
    assert 40 in during  # it did stream at 40
    assert runner.panel.stats()["brightness"] == 100
    during.clear()
    rc, s, err = run(capsys, "pattern:walk", "--frames", "5", "--port", URL, "--layout", str(HEX256))
    assert rc == 0, err
    assert during and set(during) == {100}  # the second stream, without --brightness, never ran at 40


def test_brightness_stays_with_keep(panel, capsys):
    runner = panel["runner"]
    rc, s, err = run(capsys, "pattern:solid:808080", "--keep", "--port", URL, "--layout", str(HEX256),
                     "--brightness", "40", *GUARD)
    assert rc == 0, err
    assert runner.panel.stats()["brightness"] == 40
    assert s["frames_submitted"] == 1 and s["end"] == "shown"


def test_a_bad_frame_on_stdin_mid_run_ends_it_with_the_summary_and_then_the_error(tmp_path):
    raw = np.full((32, 48, 3), 200, np.uint8).tobytes() * 2 + b"\x01" * 100  # 2 frames, then a broken one
    out = subprocess.run([*CLI, "stream", "-", "--size", "48x32", "--port", URL, "--layout", str(HEX256),
                          "--fps", "20", "--json"], input=raw, capture_output=True, cwd=ROOT, timeout=120)
    err = out.stderr.decode().strip().splitlines()
    assert out.returncode == 2, err  # the input's fault
    s = json.loads(out.stdout)
    assert s["frames_submitted"] == 2 and s["end"] == "error" and s["exit_frames"] == 1
    assert err == [f"latpanel: error: {s['error']}"] and "100 bytes after 2 whole frames" in s["error"]
