"""Building C into the cache (latpanel.cbuild) and finding what the package ships
(latpanel.resources, latpanel.layout.shipped): layouts by name, the source list's files."""
from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from latpanel.cbuild import shared_library
from latpanel.cli import main
from latpanel.errors import RuntimeFailure

ROOT = Path(__file__).resolve().parents[1]


def test_a_compile_error_is_one_line_naming_the_build_and_leaves_nothing_half_built(tmp_path, monkeypatch):
    monkeypatch.setenv("LATPANEL_CACHE_DIR", str(tmp_path / "cache"))
    bad = tmp_path / "bad.c"
    bad.write_text("int f(void) { return undeclared_name; }\n")
    with pytest.raises(RuntimeFailure) as info:
        shared_library("bad", [bad], [tmp_path], {}, what="the test library")
    message = str(info.value)
    assert message.startswith("building the test library failed: ") and "\n" not in message
    assert "undeclared_name" in message
    assert [p.name for p in (tmp_path / "cache" / "native").iterdir() if not p.name.startswith(".")] == []


def test_the_same_inputs_find_the_library_and_an_edited_source_builds_another(tmp_path, monkeypatch):
    monkeypatch.setenv("LATPANEL_CACHE_DIR", str(tmp_path / "cache"))
    src = tmp_path / "f.c"
    src.write_text("int f(void) { return 1; }\n")
    first = shared_library("f", [src], [tmp_path], {"g.h": "#define G 1\n"}, what="f")
    stamp = first.stat().st_mtime_ns
    assert shared_library("f", [src], [tmp_path], {"g.h": "#define G 1\n"}, what="f") == first
    assert first.stat().st_mtime_ns == stamp  # found, not rebuilt
    assert shared_library("f", [src], [tmp_path], {"g.h": "#define G 2\n"}, what="f") != first  # generated header
    src.write_text("int f(void) { return 2; }\n")
    assert shared_library("f", [src], [tmp_path], {"g.h": "#define G 1\n"}, what="f") != first  # source


def test_layout_list_shows_every_shipped_layout(capsys):
    assert main(["layout", "list", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert sorted(r["name"] for r in rows) == sorted(p[:-5] for p in os.listdir(ROOT / "hw_layouts")
                                                     if p.endswith(".json"))
    quad = next(r for r in rows if r["name"] == "quad1024")
    document = json.loads((ROOT / "hw_layouts" / "quad1024.json").read_text())
    cols, rows_ = document["modules"]["grid"]
    assert quad["cells"] == cols * rows_ * document["module"]["cells"] and quad["modules"] == f"{cols}x{rows_}"


def test_a_layout_is_found_by_name_anywhere_and_a_file_of_that_name_comes_first(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["layout", "check", "hex256", "--json"]) == 0
    by_name = json.loads(capsys.readouterr().out)
    assert main(["layout", "check", str(ROOT / "hw_layouts" / "hex256.json"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == by_name
    assert main(["layout", "check", "hex256.json", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == by_name
    # a file called hex256 here is what the argument means
    (tmp_path / "hex256").write_text("{}")
    assert main(["layout", "check", "hex256"]) == 2
    assert "hex256" in capsys.readouterr().err
    # an unknown name is a missing file, one line
    assert main(["layout", "check", "nosuchlayout"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nosuchlayout" in err


def test_a_sim_url_takes_a_layout_name(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["stream", "pattern:bars", "--port", "sim://hex256", "--layout", "hex256", "--frames", "1",
                 "--keep", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["frames_shown"] == 1
