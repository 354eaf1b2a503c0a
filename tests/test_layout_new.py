"""`latpanel layout new` writes a layout that passes check, with the searched lattice."""
import json
from fractions import Fraction

from pathlib import Path

import pytest

from latpanel.cli import main
from latpanel.lattice import Aspect, Rank1Lattice, search
from latpanel.layout import load_layout
from latpanel.layout.new import default_scan_lines

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("cells,grid,size,family", [
    (256, "1x1", "160x160", "korobov"),
    (512, "1x1", "320x160", "korobov"),
    (64, "2x1", "80x50", "coprime"),
    (128, "1x2", "100x100", "general"),
])
def test_new_passes_check_and_uses_the_search(tmp_path, capsys, cells, grid, size, family):
    out = tmp_path / "p.json"
    assert main(["layout", "new", "p", "--cells", str(cells), "--modules", grid, "--module-size", size,
                 "--family", family, "-o", str(out)]) == 0
    layout = load_layout(str(out))
    assert capsys.readouterr().out == f"{out}: layout id {layout.layout_id}\n"
    w, h = (float(v) for v in size.split("x"))
    found = search(cells, family, Aspect.of(w, h))
    assert layout.lattice.g == found.g and layout.lattice.min_dist2 == found.min_dist2
    centred = Rank1Lattice(cells, found.g, aspect=Aspect.of(w, h)).centred_shift()
    assert layout.lattice.shift == centred and all(isinstance(s, Fraction) for s in centred)
    assert main(["layout", "check", str(out)]) == 0


def test_shipped_layouts_are_what_new_generates():
    """The shipped files are `layout new` output (descriptions aside): same lattice, same drive."""
    for name, cells, size in (("hex256", 256, (160, 160)), ("rect512", 512, (320, 160))):
        layout = load_layout(str(ROOT / "hw_layouts" / f"{name}.json"))
        assert layout.lattice.g == search(cells, "korobov", Aspect.of(*size)).g
        assert layout.scan_lines == 16 and layout.module_count == 1
    quad = load_layout(str(ROOT / "hw_layouts" / "quad1024.json"))
    assert quad.grid == (2, 2) and quad.cells_total == 1024 and quad.lattice.g == (1, 30)


def test_default_scan_lines():
    assert [default_scan_lines(n) for n in (2, 16, 64, 256, 512, 1024, 4096, 65536)] == [1, 4, 8, 16, 16, 32, 32, 32]


def test_select_addressing_and_options(tmp_path, capsys):
    out = tmp_path / "s.json"
    assert main(["layout", "new", "s", "--cells", "64", "--modules", "2x2", "--module-size", "50x50",
                 "--addressing", "select", "--order", "serpentine", "--map", "columns", "--channels", "4",
                 "--ma-per-channel", "10,11,12,13", "--scan-lines", "4", "-o", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["modules"] == {"grid": [2, 2], "addressing": "select", "select_bits": 2, "order": "serpentine"}
    assert doc["drive"]["chain"] == {"columns": 16, "channels_per_cell": 4, "color_order": "RGBW", "length": 64}
    layout = load_layout(str(out))
    assert layout.order == [(0, 0), (1, 0), (1, 1), (0, 1)]
    assert layout.full_white_ma == 16 * (10 + 11 + 12 + 13)  # one selected module lit at a time
    assert doc["power"]["budget_ma"] == 800


def test_new_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "x.json"
    out.write_text("keep me")
    argv = ["layout", "new", "x", "--cells", "16", "--modules", "1x1", "--module-size", "40x40", "-o", str(out)]
    assert main(argv) == 2
    assert capsys.readouterr().err == f"latpanel: error: -o {out}: exists; use --force to overwrite it\n"
    assert out.read_text() == "keep me"
    assert main(argv + ["--force"]) == 0
    assert load_layout(str(out)).cells == 16


def test_new_default_path_is_the_name_in_the_cwd(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["layout", "new", "tiny", "--cells", "8", "--modules", "1x1", "--module-size", "10x10"]) == 0
    assert (tmp_path / "tiny.json").exists()


@pytest.mark.parametrize("extra,needle", [
    (["--cells", "300"], "--cells 300: expected a power of two from 2 to 65536"),
    (["--cells", "64", "--scan-lines", "3"], "--scan-lines: 3 is not a power of two"),
    (["--cells", "64", "--modules", "3x1", "--addressing", "select"], "3 modules is not a power of two"),
    (["--cells", "64", "--modules", "2y2"], "--modules"),
    (["--cells", "64", "--channels", "2"], "--color-order: no default for 2 channels"),
    (["--cells", "64", "--channels", "2", "--color-order", "RGB"], "names 3 channels, but channels_per_cell is 2"),
    (["--cells", "64", "--ma-per-channel", "1,2"], "--ma-per-channel: 2 values for 3 channels"),
])
def test_new_bad_options(tmp_path, capsys, extra, needle):
    argv = ["layout", "new", "bad", "--modules", "1x1", "--module-size", "40x40", "-o", str(tmp_path / "b.json")]
    assert main(argv + extra) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "b.json").exists()
