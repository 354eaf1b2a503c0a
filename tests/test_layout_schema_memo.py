"""A layout that passed the schema once is not validated again (the validator's import is most of a
repeated `latpanel stream` start); anything that could change the verdict validates again."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from latpanel.layout import schema

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LATPANEL_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.fixture
def counted(monkeypatch):
    calls = []
    real = schema._validate

    def validate(document):
        calls.append(document)
        return real(document)

    monkeypatch.setattr(schema, "_validate", validate)
    return calls


def doc():
    return json.loads((ROOT / "hw_layouts" / "hex256.json").read_text())


def test_a_valid_document_is_validated_once(cache, counted):
    assert schema.schema_problems(doc()) == []
    assert schema.schema_problems(doc()) == []
    assert len(counted) == 1
    assert len(list((cache / "valid-layouts").iterdir())) == 1


def test_an_invalid_document_is_never_remembered(cache, counted):
    bad = doc()
    bad["module"]["cells"] = 256.0
    first = schema.schema_problems(bad)
    assert first and schema.schema_problems(bad) == first
    assert len(counted) == 2
    assert not (cache / "valid-layouts").exists()


def test_any_change_to_the_document_or_the_schema_validates_again(cache, counted, tmp_path, monkeypatch):
    schema.schema_problems(doc())
    changed = doc()
    changed["drive"]["lsb_ns"] += 1
    assert schema.schema_problems(changed) == []
    assert len(counted) == 2
    stricter = tmp_path / "layout.schema.json"
    shutil.copy(schema.SCHEMA_PATH, stricter)
    s = json.loads(stricter.read_text())
    s["properties"]["drive"]["properties"]["lsb_ns"]["maximum"] = 100
    stricter.write_text(json.dumps(s))
    monkeypatch.setattr(schema, "SCHEMA_PATH", stricter)
    schema.validator.cache_clear()
    try:
        assert schema.schema_problems(doc()) == ["drive.lsb_ns: 200 is outside [1, 100]"]
    finally:
        schema.validator.cache_clear()
    assert len(counted) == 3


def test_an_unwritable_cache_only_costs_time(tmp_path, monkeypatch, counted):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("LATPANEL_CACHE_DIR", str(blocker))  # a file: no folder can be made in it
    assert schema.schema_problems(doc()) == []
    assert schema.schema_problems(doc()) == []
    assert len(counted) == 2
