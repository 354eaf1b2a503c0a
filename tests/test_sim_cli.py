"""`latpanel sim` on a pty as a subprocess, `latpanel info` against it, outputs, bad inputs."""
import json
import os
import select
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
HEX256 = ROOT / "hw_layouts" / "hex256.json"
SIM = [sys.executable, "-m", "latpanel"]


def first_line(proc, timeout=30.0) -> str:
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    assert ready, "no pty path on stdout"
    return proc.stdout.readline().strip()


def test_sim_on_a_pty_answers_info_and_writes_outputs_on_sigterm(tmp_path):
    snap, rec, video = tmp_path / "snap.png", tmp_path / "run.npz", tmp_path / "run.mp4"
    proc = subprocess.Popen([*SIM, "sim", "--layout", str(HEX256), "--snapshot", str(snap), "--record", str(rec),
                             "--video", str(video), "--outlines", "--beside-source"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        path = first_line(proc)
        assert path.startswith("/dev/"), path
        out = subprocess.run([*SIM, "info", "--port", path, "--json"], capture_output=True, text=True, timeout=30)
        assert out.returncode == 0, out.stderr
        from latpanel.layout.load import load_layout

        assert json.loads(out.stdout)["info"]["layout_id"] == load_layout(str(HEX256)).layout_id
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert snap.stat().st_size > 0 and video.stat().st_size > 0
    data = np.load(rec)
    assert data["cells"].dtype == np.uint8 and data["cells"].shape[1:] == (256, 3)
    assert len(data["frame_ids"]) == len(data["cells"]) >= 1
    assert data["frame_ids"][0] == -1  # dark until a frame comes


def test_sigint_also_ends_it_cleanly(tmp_path):
    proc = subprocess.Popen([*SIM, "sim", "--layout", str(HEX256), "--snapshot", str(tmp_path / "s.png")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    first_line(proc)
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=30)
    assert proc.returncode == 0
    assert (tmp_path / "s.png").exists()


def test_duration_and_numbered_snapshots(tmp_path):
    snap = tmp_path / "p.png"
    out = subprocess.run([*SIM, "sim", "--layout", str(HEX256), "--duration", "0.05", "--speed", "0",
                          "--snapshot", str(snap), "--snapshot-every", "20"],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert snap.exists()
    assert sorted(p.name for p in tmp_path.glob("p-*.png"))[:1] == ["p-000020.png"]


@pytest.mark.parametrize("args, message", [
    (["--layout", "hw_layouts/missing.json"], "no such file"),
    (["--layout", "tests/layouts_invalid"], "directory"),
    (["--layout", "tests/layouts_invalid/bit_depth.json"], "bit_depth.json"),
    (["--layout", "hw_layouts/hex256.json", "--ber", "3"], "--ber"),
    (["--layout", "hw_layouts/hex256.json", "--snapshot-every", "5"], "--snapshot-every needs --snapshot"),
    ([], "--layout"),
])
def test_bad_input_is_one_line_and_exit_2(args, message):
    out = subprocess.run([sys.executable, "-m", "latpanel", "sim", *args], capture_output=True, text=True,
                         timeout=60, cwd=ROOT)
    assert out.returncode == 2, out.stderr
    assert out.stdout == ""
    assert len(out.stderr.strip().splitlines()) == 1 and message in out.stderr, out.stderr


def test_an_invalid_layout_file_is_exit_2(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"name": 5}')
    out = subprocess.run([sys.executable, "-m", "latpanel", "sim", "--layout", str(bad)], capture_output=True,
                         text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 2 and out.stderr.startswith("latpanel: error:"), out.stderr


def test_info_reaches_the_url_handler_too():
    out = subprocess.run([*SIM, "info", "--port", "sim://hw_layouts/hex256.json", "--json"], capture_output=True,
                         text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["info"]["cells_per_module"] == 256
    bad = subprocess.run([sys.executable, "-m", "latpanel", "info", "--port", "sim://hw_layouts/hex256.json?ber=x"],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
