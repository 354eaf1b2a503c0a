"""The layout id hashes what the hardware is: formatting and descriptions don't change it, hardware does."""
import copy
import json
from pathlib import Path

import pytest

from latpanel.layout import validate
from latpanel.layout.load import parse

ROOT = Path(__file__).resolve().parents[1]


def load(name):
    return json.loads((ROOT / "hw_layouts" / f"{name}.json").read_text())


def layout_id(doc):
    return validate(doc, "test.json").layout_id


def reordered(value):
    """The same JSON with every object's keys in reverse order."""
    if isinstance(value, dict):
        return {k: reordered(value[k]) for k in reversed(list(value))}
    if isinstance(value, list):
        return [reordered(v) for v in value]
    return value


@pytest.mark.parametrize("name", ["hex256", "quad1024", "rect512"])
def test_id_is_stable_across_reformatting(name):
    text = (ROOT / "hw_layouts" / f"{name}.json").read_text()
    doc = parse(text, name)
    ident = layout_id(doc)
    compact = json.dumps(doc, separators=(",", ":"))
    spread = json.dumps(reordered(doc), indent=7, sort_keys=False)
    assert layout_id(parse(compact, name)) == ident
    assert layout_id(parse(spread, name)) == ident


def test_description_and_integral_floats_do_not_change_the_id():
    doc = load("hex256")
    ident = layout_id(doc)
    other = copy.deepcopy(doc)
    other["description"] = "something else entirely"
    other["module"]["size_mm"] = [160.0, 160.0]
    assert layout_id(other) == ident
    del other["description"]
    assert layout_id(other) == ident


def test_the_shipped_ids_differ():
    assert len({layout_id(load(n)) for n in ("hex256", "quad1024", "rect512")}) == 3


def test_rule_and_its_table_give_the_same_id_and_a_swap_does_not():
    doc = load("hex256")
    layout = validate(doc, "x.json")
    as_table = copy.deepcopy(doc)
    as_table["demux_map"] = {"table": [list(e) for e in layout.demux]}
    assert layout_id(as_table) == layout.layout_id
    swapped = copy.deepcopy(as_table)
    t = swapped["demux_map"]["table"]
    t[0], t[1] = t[1], t[0]
    assert layout_id(swapped) != layout.layout_id


def test_order_name_and_its_list_give_the_same_id():
    doc = load("quad1024")
    explicit = copy.deepcopy(doc)
    explicit["modules"]["order"] = [[0, 0], [1, 0], [0, 1], [1, 1]]
    assert layout_id(explicit) == layout_id(doc)
    explicit["modules"]["order"] = [[0, 0], [1, 0], [1, 1], [0, 1]]
    assert layout_id(explicit) != layout_id(doc)
    doc["modules"]["order"] = "serpentine"
    assert layout_id(explicit) == layout_id(doc)


CHANGES = {
    "name": lambda d: d.update(name="hex256b"),
    "size": lambda d: d["module"].update(size_mm=[160, 160.5]),
    "g": lambda d: d["module"]["lattice"].update(g=[1, 98]),
    "shift": lambda d: d["module"]["lattice"].update(shift=[0.5, 0.00390625]),
    "family": lambda d: d["module"]["lattice"].update(family="general"),
    "grid": lambda d: d["modules"].update(grid=[2, 1]),
    "addressing": lambda d: d["modules"].update(addressing="select", select_bits=0),
    "scan": lambda d: d["drive"].update(scan_lines=8, address_bits=3) or d["drive"]["chain"].update(columns=32, length=96),
    "colour order": lambda d: d["drive"]["chain"].update(color_order="GRB"),
    "bit depth": lambda d: d["drive"].update(bit_depth=10),
    "lsb": lambda d: d["drive"].update(lsb_ns=201),
    "blank": lambda d: d["drive"].update(blank_ns=400),
    "map rule": lambda d: d.update(demux_map={"rule": "columns"}),
    "current": lambda d: d["power"].update(ma_per_channel=[20, 20, 19]),
    "budget": lambda d: d["power"].update(budget_ma=1001),
}


@pytest.mark.parametrize("change", sorted(CHANGES))
def test_any_hardware_change_changes_the_id(change):
    doc = load("hex256")
    changed = copy.deepcopy(doc)
    CHANGES[change](changed)
    assert layout_id(changed) != layout_id(doc)
