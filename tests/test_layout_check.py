"""`latpanel layout check`: shipped layouts pass, each invalid layout fails with its exact messages."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from latpanel.cli import main

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "hw_layouts").glob("*.json"))
INVALID = ROOT / "tests" / "layouts_invalid"
EXPECTED = json.loads((INVALID / "expected.json").read_text())


def stderr_line(path: str, message: str) -> str:
    # a JSON syntax message starts with ":line:col:" and is attached to the file name directly
    return f"latpanel: error: {path}{message if message.startswith(':') else ': ' + message}"


def test_the_three_layouts_are_shipped():
    assert [p.name for p in SHIPPED] == ["hex256.json", "quad1024.json", "rect512.json"]


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_layouts_pass(path, capsys):
    assert main(["layout", "check", str(path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"{path}: ok\n") and "layout id" in out and "min distance" in out


def test_check_json_summary(capsys):
    assert main(["layout", "check", str(ROOT / "hw_layouts" / "quad1024.json"), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["ok"] is True and r["name"] == "quad1024"
    assert (r["cells"], r["modules"], r["cells_per_module"], r["scan_lines"]) == (1024, 4, 256, 16)
    assert r["lattice"] == {"n": 256, "g": [1, 30], "shift": [1 / 512, 1 / 256], "family": "korobov"}
    assert len(r["layout_id"]) == 8 and int(r["layout_id"], 16) >= 0
    # L(256, (1, 30)): squared minimum distance 277 in units of 1/256 of the 160 mm module
    assert r["min_dist_mm"] == pytest.approx(277 ** 0.5 / 256 * 160)
    assert 0.96 < r["hex_ratio"] < 1


def test_every_invalid_file_has_an_expectation():
    files = {p.name for p in INVALID.glob("*.json")} - {"expected.json"}
    assert files == set(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_invalid_layout_fails_with_its_messages(name, capsys):
    path = str(INVALID / name)
    assert main(["layout", "check", path]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.splitlines() == [stderr_line(path, m) for m in EXPECTED[name]]


@pytest.mark.parametrize("name", ["demux_table_collision.json", "syntax_error.json"])
def test_invalid_layout_json_errors(name, capsys):
    path = str(INVALID / name)
    assert main(["layout", "check", path, "--json"]) == 2
    r = json.loads(capsys.readouterr().out)
    assert r["ok"] is False
    assert r["errors"] == [stderr_line(path, m)[len("latpanel: error: "):] for m in EXPECTED[name]]


def test_missing_file(capsys, tmp_path):
    path = str(tmp_path / "nope.json")
    assert main(["layout", "check", path]) == 2
    assert capsys.readouterr().err == f"latpanel: error: {path}: no such file\n"


def test_not_utf8(capsys, tmp_path):
    path = tmp_path / "binary.json"
    path.write_bytes(b'{"name": "\xff"}')
    assert main(["layout", "check", str(path)]) == 2
    assert "not a JSON text: invalid UTF-8 at byte 10" in capsys.readouterr().err


def test_all_problems_are_reported(capsys, tmp_path):
    doc = json.loads((ROOT / "hw_layouts" / "hex256.json").read_text())
    doc["drive"]["address_bits"] = 3
    doc["drive"]["chain"]["length"] = 40
    doc["power"]["ma_per_channel"] = [20]
    path = tmp_path / "three.json"
    path.write_text(json.dumps(doc))
    assert main(["layout", "check", str(path)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [
        f"latpanel: error: {path}: drive.address_bits: 16 scan lines need 4 address bits, not 3",
        f"latpanel: error: {path}: drive.chain.length: 40 bits, but 16 columns x 3 channels need 48",
        f"latpanel: error: {path}: power.ma_per_channel: 1 values, but channels_per_cell is 3",
    ]


def test_check_in_a_real_process():
    env = dict(os.environ, PYTHONPATH=str(ROOT / "host"))
    bad = subprocess.run([sys.executable, "-m", "latpanel", "layout", "check", str(INVALID / "unknown_key.json")],
                         capture_output=True, text=True, env=env)
    assert bad.returncode == 2 and bad.stdout == ""
    assert "drive: unknown key 'scanlines'" in bad.stderr and "Traceback" not in bad.stderr
    good = subprocess.run([sys.executable, "-m", "latpanel", "layout", "check", str(SHIPPED[0])],
                          capture_output=True, text=True, env=env)
    assert good.returncode == 0 and good.stderr == ""


def test_schema_is_a_valid_draft_2020_12_schema():
    from jsonschema import Draft202012Validator

    Draft202012Validator.check_schema(json.loads((ROOT / "hw_layouts" / "schema" / "layout.schema.json").read_text()))
