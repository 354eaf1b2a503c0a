"""`latpanel lattice ...` and the CLI conventions: JSON keys, exit statuses, one-line errors."""
import json
import subprocess
import sys
from fractions import Fraction

import pytest

from latpanel import __version__
from latpanel.cli import build_parser, main

# the keys the README lists for `lattice search --json` (search adds "candidates", net "b" and "net_shift")
KEYS = {"n", "family", "aspect", "g", "a", "min_dist2", "min_dist", "hex_ratio", "covering_radius",
        "covering_radius2", "basis", "shift"}


def run_json(capsys, *argv):
    assert main(list(argv)) == 0
    return json.loads(capsys.readouterr().out)


def test_search_json_has_the_documented_keys(capsys):
    r = run_json(capsys, "lattice", "search", "--cells", "576", "--json")
    assert KEYS <= r.keys()
    assert (r["n"], r["family"], r["aspect"], r["g"], r["a"]) == (576, "korobov", [1, 1], [1, 155], 155)
    assert r["min_dist2"] == 650
    assert abs(r["min_dist"] - 650 ** 0.5 / 576) < 1e-12
    assert len(r["basis"]) == 2


def test_search_general_rectangle_reduces_the_aspect(capsys):
    r = run_json(capsys, "lattice", "search", "-n", "56", "--family", "general", "--aspect", "320:160", "--json")
    assert r["aspect"] == [2, 1]
    assert r["family"] == "general"
    r = run_json(capsys, "lattice", "search", "-n", "56", "--family", "general", "--json")
    assert (r["g"], r["a"], r["min_dist2"]) == ([4, 7], None, 64)


def test_net_json(capsys):
    r = run_json(capsys, "lattice", "net", "--base", "5", "--json")
    assert (r["b"], r["n"], r["a"]) == (5, 25, 7)
    assert len(r["net_shift"]) == 2 and all(0 <= s < 5 for s in r["net_shift"])
    # the same shift in the format of `search` (exact fractions of the unit square): n * shift = net_shift
    assert [Fraction(p, q) * 25 for p, q in r["shift"]] == r["net_shift"]
    assert KEYS <= r.keys()


def test_show_writes_a_png(tmp_path, capsys):
    import cv2

    out = tmp_path / "fig5.png"
    assert main(["lattice", "show", "--cells", "32", "--a", "7", "--height", "400", "-o", str(out)]) == 0
    img = cv2.imread(str(out))
    assert img.shape[0] == 400 and img.std() > 10  # a drawing, not a blank
    assert main(["lattice", "show", "--fibonacci", "9", "--centred", "-o", str(tmp_path / "f.png")]) == 0


@pytest.mark.parametrize("argv,needle", [
    (["lattice", "search", "--cells", "x"], "--cells"),
    (["lattice", "search", "--cells", "0"], "must be positive"),
    (["lattice", "search", "--cells", "1"], "at least 2"),
    (["lattice", "search", "--cells", "64", "--aspect", "2"], "--aspect"),
    (["lattice", "search", "--cells", "64", "--family", "hex"], "invalid choice"),
    (["lattice", "net", "--base", "1"], "base 2"),
    (["lattice", "show", "--cells", "32", "--g", "2,4", "-o", "x.png"], "distinct points"),
    (["lattice", "show", "--cells", "32", "--a", "7", "--shift", "1,0", "-o", "x.png"], "[0, 1)"),
    (["lattice", "show", "-o", "x.png"], "--cells"),
    (["lattice"], "required"),
    (["frobnicate"], "invalid choice"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, argv, needle):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("latpanel: error:")
    assert needle in err


def test_unwritable_output_is_refused_before_work(capsys):
    assert main(["lattice", "show", "-n", "32", "--a", "7", "-o", "/proc/no/such/x.png"]) == 2
    assert "cannot create the folder" in capsys.readouterr().err


def every_subcommand(parser, prefix=()):
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield prefix + (name,)
                yield from every_subcommand(sub, prefix + (name,))


def test_help_on_every_subcommand(capsys):
    commands = list(every_subcommand(build_parser()))
    assert ("lattice", "search") in commands and ("layout", "check") in commands
    for cmd in [()] + commands:
        with pytest.raises(SystemExit) as exc:
            main(list(cmd) + ["--help"])
        assert exc.value.code == 0
        assert "usage:" in capsys.readouterr().out


def test_console_script_version_and_error_without_traceback():
    exe = [sys.executable, "-m", "latpanel"]
    out = subprocess.run(exe + ["--version"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == f"latpanel {__version__}"
    bad = subprocess.run(exe + ["lattice", "search", "--cells", "-5"], capture_output=True, text=True)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr and bad.stderr.count("\n") == 1
