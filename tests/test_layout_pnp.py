"""Pick-and-place exports: KiCad .pos and JLCPCB CPL for one module, read back with plain readers.

Expected positions are the lattice points computed here from the layout file's numbers,
x_i = (i g1 / n + s1) mod 1 times the module width (y likewise); column names are spelled as KiCad
(pcbnew's place file exporter) and JLCPCB document them, not taken from the code under test.
"""
import copy
import csv
import json
import re
from pathlib import Path

import pytest

from latpanel.cli import main
from layout_reference import document, lattice_points
from latpanel.layout import validate

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ("hex256", "quad1024", "rect512")
KICAD_COLUMNS = ["Ref", "Val", "Package", "PosX", "PosY", "Rot", "Side"]
JLCPCB_COLUMNS = ["Designator", "Mid X", "Mid Y", "Layer", "Rotation"]


def read_kicad_pos(text):
    """(comment lines, column names, rows as dicts) of a KiCad ASCII .pos file."""
    lines = text.splitlines()
    comments = [line for line in lines if line.startswith("#")]
    header = next(line for line in lines if line.startswith("# Ref"))
    columns = header[1:].split()
    body = [line for line in lines if line and not line.startswith("#")]
    rows = [dict(zip(columns, [f for f in fields if f]))
            for fields in csv.reader(body, delimiter=" ", skipinitialspace=True)]
    return comments, columns, rows


def export(tmp_path, path, fmt, capsys):
    out = tmp_path / ("out.pos" if fmt == "kicad-pos" else "out.csv")
    status = main(["layout", "export", str(path), "--format", fmt, "-o", str(out)])
    return status, (out.read_text() if out.exists() else None), capsys.readouterr()


@pytest.mark.parametrize("name", SHIPPED)
def test_kicad_pos_places_one_module_at_the_lattice_points(name, tmp_path, capsys):
    doc = document(name)
    status, text, _ = export(tmp_path, ROOT / "hw_layouts" / f"{name}.json", "kicad-pos", capsys)
    assert status == 0
    comments, columns, rows = read_kicad_pos(text)
    assert columns == KICAD_COLUMNS
    assert "## Unit = mm, Angle = deg." in comments and "## Side : top" in comments
    assert comments[0].startswith("### Footprint positions") and text.splitlines()[-1] == "## End"
    n = doc["module"]["cells"]
    assert len(rows) == n  # one module, whatever the panel's module count
    footprint = doc["led"]["footprint"].split(":")[-1]
    for i, (row, (x, y)) in enumerate(zip(rows, lattice_points(doc))):
        assert (row["Ref"], row["Val"], row["Package"]) == (f"D{i + 1}", doc["led"]["part"], footprint)
        assert float(row["PosX"]) == pytest.approx(x, abs=5.1e-5)
        assert float(row["PosY"]) == pytest.approx(y, abs=5.1e-5)
        assert (float(row["Rot"]), row["Side"]) == (0.0, "top")


@pytest.mark.parametrize("name", SHIPPED)
def test_jlcpcb_cpl_places_one_module_at_the_lattice_points(name, tmp_path, capsys):
    doc = document(name)
    status, text, _ = export(tmp_path, ROOT / "hw_layouts" / f"{name}.json", "jlcpcb-cpl", capsys)
    assert status == 0
    reader = csv.DictReader(text.splitlines())
    rows = list(reader)
    assert reader.fieldnames == JLCPCB_COLUMNS
    assert len(rows) == doc["module"]["cells"]
    for i, (row, (x, y)) in enumerate(zip(rows, lattice_points(doc))):
        assert row["Designator"] == f"D{i + 1}"
        assert float(row["Mid X"]) == pytest.approx(x, abs=5.1e-5)
        assert float(row["Mid Y"]) == pytest.approx(y, abs=5.1e-5)
        assert (row["Layer"], float(row["Rotation"])) == ("Top", 0.0)


def overhanging(doc):
    """Lattice indices whose package reaches past the module's edge, and the worst overhang."""
    w, h = doc["module"]["size_mm"]
    pw, ph = doc["led"]["package_mm"]
    over = {i: max(pw / 2 - x, x + pw / 2 - w, ph / 2 - y, y + ph / 2 - h)
            for i, (x, y) in enumerate(lattice_points(doc))}
    return {i: o for i, o in over.items() if o > 1e-9}


@pytest.mark.parametrize("name", SHIPPED)
@pytest.mark.parametrize("fmt", ["kicad-pos", "jlcpcb-cpl"])
def test_overhang_is_one_warning_line_and_still_exit_0(name, fmt, tmp_path, capsys):
    doc = document(name)
    over = overhanging(doc)
    assert over  # the edge LEDs sit 0.3125 mm from the edge: a 2 x 2 mm package reaches 0.6875 mm past it
    status, text, captured = export(tmp_path, ROOT / "hw_layouts" / f"{name}.json", fmt, capsys)
    assert status == 0 and text
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("latpanel: warning: ")
    assert f"at {len(over)} of {doc['module']['cells']} LEDs" in lines[0]
    worst = max(over.values())
    assert f"by up to {worst:.3f} mm" in lines[0]


def test_no_warning_when_every_package_fits(tmp_path, capsys):
    doc = document("quad1024")
    doc["led"]["package_mm"] = [0.6, 1.2]  # edge LEDs are 0.3125 mm from a side, 0.625 mm from the bottom
    assert not overhanging(doc)
    path = tmp_path / "small.json"
    path.write_text(json.dumps(doc))
    status, _, captured = export(tmp_path, path, "kicad-pos", capsys)
    assert status == 0 and captured.err == ""
    doc["led"]["package_mm"] = [0.6, 1.3]  # taller: the LED 0.625 mm above the bottom edge overhangs
    assert overhanging(doc)
    path.write_text(json.dumps(doc))
    status, _, captured = export(tmp_path, path, "kicad-pos", capsys)
    assert status == 0 and captured.err.startswith("latpanel: warning: ")


@pytest.mark.parametrize("fmt", ["kicad-pos", "jlcpcb-cpl"])
def test_a_layout_without_led_is_refused_in_one_line(fmt, tmp_path, capsys):
    doc = document("hex256")
    del doc["led"]
    path = tmp_path / "noled.json"
    path.write_text(json.dumps(doc))
    status, text, captured = export(tmp_path, path, fmt, capsys)
    assert status == 2 and text is None
    assert captured.err.count("\n") == 1 and captured.err.startswith(f"latpanel: error: {path}: ")
    assert '"led"' in captured.err and "Traceback" not in captured.err


def test_csv_stays_the_whole_panel(tmp_path, capsys):
    doc = document("quad1024")
    status, text, _ = export(tmp_path, ROOT / "hw_layouts" / "quad1024.json", "csv", capsys)
    assert status == 0
    rows = list(csv.DictReader(text.splitlines()))
    assert len(rows) == 4 * doc["module"]["cells"] and rows[-1]["designator"] == "LED1024"


def test_the_led_part_is_not_part_of_the_layout_id():
    # ids of the shipped layouts as they were before they had an "led": built firmware keeps matching
    known = {"hex256": "17b93211", "quad1024": "0e9ef8ac"}
    for name, ident in known.items():
        doc = document(name)
        assert validate(doc, "x.json").layout_id == ident
        changed = copy.deepcopy(doc)
        changed["led"] = {"part": "OTHER-LED", "footprint": "Other:Thing", "package_mm": [3.5, 3.5]}
        assert validate(changed, "x.json").layout_id == ident
        del changed["led"]
        assert validate(changed, "x.json").layout_id == ident


@pytest.mark.parametrize("led,message", [
    ({"part": "X", "footprint": "F"}, "missing key 'package_mm'"),
    ({"part": "X", "footprint": "F", "package_mm": [2, 0]}, "must be greater than 0"),
    ({"part": "X", "footprint": "LIB:has space", "package_mm": [2, 2]}, "does not match"),
    ({"part": "", "footprint": "F", "package_mm": [2, 2]}, "does not match"),
    ({"part": "X", "footprint": "F", "package_mm": [2, 2], "colour": "red"}, "unknown key 'colour'"),
])
def test_schema_checks_the_led(led, message):
    doc = document("hex256")
    doc["led"] = led
    with pytest.raises(Exception) as info:
        validate(doc, "x.json")
    assert any(line.startswith("x.json: led") and message in line for line in info.value.lines), info.value.lines


def test_designators_and_frame_are_per_module_on_a_multi_module_panel(tmp_path, capsys):
    """quad1024 has 4 modules; the file holds one module's 256 LEDs, all inside one module's outline."""
    doc = document("quad1024")
    status, text, _ = export(tmp_path, ROOT / "hw_layouts" / "quad1024.json", "kicad-pos", capsys)
    _, _, rows = read_kicad_pos(text)
    w, h = doc["module"]["size_mm"]
    assert [r["Ref"] for r in rows] == [f"D{i}" for i in range(1, 257)]
    assert all(0 < float(r["PosX"]) < w and 0 < float(r["PosY"]) < h for r in rows)
    assert re.search(r"4 identical modules", text.splitlines()[0])
