"""The conventions every command keeps (README, Errors): bad input is one line and exit 2 before any
work; a device or link failure is one line and exit 1; outputs are checked before work, by one rule
for names, formats and folders; argparse errors are one line that names the help to read."""
from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from latpanel.cli import build_parser, main
from test_flash_update import make_image

ROOT = Path(__file__).resolve().parents[1]
HEX256 = str(ROOT / "hw_layouts" / "hex256.json")
QUAD1024 = str(ROOT / "hw_layouts" / "quad1024.json")


def run(capsys, *argv, status=2):
    """main(argv) must give `status` with exactly one `latpanel: error:` line on stderr."""
    got = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert got == status, (got, err)
    assert err.count("\n") == 1 and err.startswith("latpanel: error: "), err
    assert "Traceback" not in err
    return err


# ---- limits before work, and one-line refusals instead of tracebacks

def test_layout_new_checks_the_schema_limits_before_searching(capsys, monkeypatch, tmp_path):
    import latpanel.layout.new as new

    def no_search(*a, **k):
        raise AssertionError("searched for a layout the schema refuses")

    monkeypatch.setattr(new, "search", no_search)
    for cells in ("1073741824", "16777216", "131072"):
        err = run(capsys, "layout", "new", "a", "--cells", cells, "--modules", "1x1", "--module-size", "200x200",
                  "-o", tmp_path / "a.json")
        assert "65536" in err  # the schema's maximum, read from the schema
    run(capsys, "layout", "new", "a", "--cells", "256", "--modules", "257x1", "--module-size", "200x200",
        "-o", tmp_path / "a.json")
    assert not (tmp_path / "a.json").exists()


def test_oversized_raw_frames_are_refused(capsys):
    err = run(capsys, "stream", "-", "--size", "100000x100000", "--port", "loop://", "--layout", HEX256)
    assert "--size" in err


def test_oversized_pictures_are_refused_before_work(capsys, tmp_path):
    err = run(capsys, "sim", "--layout", HEX256, "--scale", "1000", "--snapshot", tmp_path / "big.png",
              "--duration", "0.01")
    assert "--scale 1000" in err and "16384" in err
    err = run(capsys, "lattice", "show", "--cells", "56", "--height", "100000", "-o", tmp_path / "l.png")
    assert "--height 100000" in err
    err = run(capsys, "layout", "show", QUAD1024, "--scale", "100", "-o", tmp_path / "q.png")
    assert "16384" in err
    assert not list(tmp_path.iterdir())


def test_a_board_layout_of_another_size_is_one_line(capsys):
    err = run(capsys, "sim", "--layout", HEX256, "--board-layout", QUAD1024, "--duration", "0.01")
    assert "--board-layout" in err and "1024 cells" in err


def test_a_tiny_module_draws_or_refuses_in_one_line(capsys, tmp_path):
    layout = tmp_path / "tiny.json"
    assert main(["layout", "new", "tiny", "--cells", "256", "--modules", "1x1", "--module-size", "0.01x0.01",
                 "-o", str(layout)]) == 0
    capsys.readouterr()
    err = run(capsys, "layout", "show", layout, "-o", tmp_path / "tiny.png")
    assert "smaller than 1 px" in err
    assert main(["layout", "show", str(layout), "--scale", "20000", "-o", str(tmp_path / "tiny.png")]) == 0


# ---- outputs: names, formats and folders, one rule

def _option_help(argv_prefix: list[str], option: str) -> str:
    parser = build_parser()
    sub = parser
    for word in argv_prefix:
        sub = next(a for a in sub._actions if a.dest in ("group", "command")).choices[word]
    return next(a for a in sub._actions if option in a.option_strings).help


PICTURE_OPTIONS = [
    (["layout", "show"], "-o", lambda out: ["layout", "show", HEX256, "-o", out]),
    (["lattice", "show"], "-o", lambda out: ["lattice", "show", "--cells", "32", "--a", "7", "--height", "200",
                                             "-o", out]),
    (["sim"], "--snapshot", lambda out: ["sim", "--layout", HEX256, "--snapshot", out, "--duration", "0.01",
                                         "--speed", "0"]),
    (["stream"], "--preview", lambda out: ["stream", "pattern:bars", "--port", f"sim://{HEX256}", "--layout", HEX256,
                                           "--frames", "1", "--preview", out]),
    (["sim"], "--video", lambda out: ["sim", "--layout", HEX256, "--video", out, "--duration", "0.01",
                                      "--speed", "0"]),
]
CANDIDATES = (".png", ".jpg", ".jpeg", ".bmp", ".tiff", ".gif", ".mkv", ".mp4", ".avi", ".webp")


@pytest.mark.parametrize("prefix, option, argv", PICTURE_OPTIONS, ids=[f"{' '.join(p)} {o}" for p, o, _ in
                                                                       PICTURE_OPTIONS])
def test_the_help_names_exactly_the_formats_the_option_writes(capsys, tmp_path, prefix, option, argv):
    named = set(re.findall(r"\.(?:png|jpe?g|bmp|tiff|gif|mkv|mp4|avi|webp)\b", _option_help(prefix, option)))
    assert named, f"the help of {' '.join(prefix)} {option} names no format"
    for ext in CANDIDATES:
        out = tmp_path / f"x{ext}"
        status = main(argv(str(out)))
        err = capsys.readouterr().err
        if ext in named:
            assert status == 0 and out.exists(), (ext, err)
        else:
            assert status == 2 and err.count("\n") == 1 and option in err, (ext, err)
            assert not out.exists()
    err = run(capsys, *argv(str(tmp_path / "noext")))
    assert "no extension" in err


@pytest.mark.parametrize("prefix, option, argv", PICTURE_OPTIONS[:4], ids=[f"{' '.join(p)} {o}" for p, o, _ in
                                                                           PICTURE_OPTIONS[:4]])
def test_unwritable_outputs_are_refused_before_work(capsys, prefix, option, argv):
    err = run(capsys, *argv("/proc/latpanel-test/x.png"))
    assert option in err and "/proc" in err


@pytest.mark.parametrize("argv", [
    lambda d: ["layout", "show", HEX256, "-o", d / "a" / "b" / "x.png"],
    lambda d: ["layout", "export", HEX256, "--format", "c", "-o", d / "a" / "b" / "x.h"],
    lambda d: ["layout", "new", "x", "--cells", "16", "--modules", "1x1", "--module-size", "10x10",
               "-o", d / "a" / "b" / "x.json"],
    lambda d: ["lattice", "show", "--cells", "32", "--a", "7", "--height", "200", "-o", d / "a" / "b" / "x.png"],
    lambda d: ["sim", "--layout", HEX256, "--speed", "0", "--duration", "0.01", "--snapshot", d / "a" / "b" / "x.png",
               "--record", d / "a" / "c" / "r.npz"],
    lambda d: ["stream", "pattern:bars", "--port", f"sim://{HEX256}", "--layout", HEX256, "--frames", "1",
               "--preview", d / "a" / "b" / "x.png", "--dump", d / "a" / "c" / "x.npy"],
], ids=["layout show", "layout export", "layout new", "lattice show", "sim", "stream"])
def test_missing_folders_are_created_by_every_command(capsys, tmp_path, argv):
    args = [str(a) for a in argv(tmp_path)]
    assert main(args) == 0, capsys.readouterr().err
    outputs = [a for a in args if a.startswith(str(tmp_path))]
    assert outputs and all(Path(o).is_file() for o in outputs)


def test_a_failed_write_keeps_the_previous_file(tmp_path, monkeypatch):
    from latpanel import outputs
    from latpanel.errors import RuntimeFailure

    target = tmp_path / "x.txt"
    target.write_text("previous")

    def broken_replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(outputs.os, "replace", broken_replace)
    with pytest.raises(RuntimeFailure, match="No space left"):
        outputs.write_text(target, "new")
    assert target.read_text() == "previous"
    assert [p.name for p in tmp_path.iterdir()] == ["x.txt"]  # no temporary file left behind


def test_layout_new_never_overwrites_without_force(capsys, tmp_path):
    out = tmp_path / "x.json"
    out.write_text("mine")
    err = run(capsys, "layout", "new", "x", "--cells", "16", "--modules", "1x1", "--module-size", "10x10",
              "-o", out)
    assert "--force" in err and out.read_text() == "mine"


# ---- one exit-status rule

@pytest.fixture
def silent_pty():
    """A serial port nobody answers on."""
    master, slave = os.openpty()
    yield os.ttyname(slave)
    os.close(master)
    os.close(slave)


@pytest.fixture
def image_file(tmp_path):
    path = tmp_path / "fw.lpfw"
    path.write_bytes(make_image(size=4096))
    return path


COMMANDS_ON_A_PORT = {
    "info": lambda port, img: ["info", "--port", port, "--timeout", "0.5"],
    "flash": lambda port, img: ["flash", img, "--port", port, "--timeout", "0.5"],
    "stream": lambda port, img: ["stream", "pattern:bars", "--port", port, "--layout", HEX256, "--timeout", "0.5"],
}


@pytest.mark.parametrize("command", sorted(COMMANDS_ON_A_PORT))
def test_a_port_that_cannot_be_opened_is_exit_1(capsys, command, image_file):
    err = run(capsys, *COMMANDS_ON_A_PORT[command]("/dev/no-such-port", image_file), status=1)
    assert "/dev/no-such-port" in err


@pytest.mark.parametrize("command", sorted(COMMANDS_ON_A_PORT))
def test_no_answer_is_exit_1(capsys, command, image_file, silent_pty):
    err = run(capsys, *COMMANDS_ON_A_PORT[command](silent_pty, image_file), status=1)
    assert "no answer" in err


@pytest.mark.parametrize("command", sorted(COMMANDS_ON_A_PORT))
def test_a_bad_argument_is_exit_2(capsys, command, image_file):
    argv = COMMANDS_ON_A_PORT[command]("loop://", image_file)
    argv[argv.index("--timeout") + 1] = "-1"
    run(capsys, *argv, status=2)


@pytest.mark.parametrize("command", ["flash", "stream"])
def test_a_missing_input_file_is_exit_2(capsys, command, tmp_path):
    argv = COMMANDS_ON_A_PORT[command]("loop://", tmp_path / "missing.lpfw")
    if command == "stream":
        argv[1] = str(tmp_path / "missing.png")
    err = run(capsys, *argv, status=2)
    assert "missing" in err


# ---- argparse's errors

@pytest.mark.parametrize("argv, names", [
    (["stream"], "latpanel stream --help"),
    (["layout", "check"], "latpanel layout check --help"),
    (["bogus"], "latpanel --help"),
    (["layout", "check", HEX256, "--bogus"], "latpanel layout check --help"),
])
def test_usage_errors_are_one_line_with_no_doubled_prefix(capsys, argv, names):
    err = run(capsys, *argv)
    assert err.count("latpanel:") == 1 and "latpanel: error: latpanel" not in err
    assert names in err


@pytest.mark.parametrize("argv, commands", [([], ["lattice", "layout", "stream", "flash"]),
                                            (["layout"], ["check", "new", "show", "export"])])
def test_a_group_without_a_command_prints_its_usage(capsys, argv, commands):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: latpanel")
    assert all(re.search(rf"^\s+{c}\s", err, re.M) for c in commands)


def test_an_unquoted_glob_gets_a_hint(capsys, tmp_path):
    files = [tmp_path / f"f{k}.png" for k in range(3)]
    for f in files:
        f.write_bytes(b"")
    err = run(capsys, "stream", *files, "--port", "loop://", "--layout", HEX256)
    assert "quote" in err and "*.png" in err
