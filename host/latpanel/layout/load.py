"""Reading a layout file: strict JSON, then the schema, then the semantic checks.

Every problem found is reported, one line each; a file that cannot be read or parsed gives one line.
"""
from __future__ import annotations

import json

from ..errors import UserError
from .checks import semantic_problems
from .jsonpath import format_path
from .model import Layout
from .schema import schema_problems


class LayoutInvalid(UserError):
    """A layout file that cannot be used; `lines` are the messages, each prefixed by the file name."""

    def __init__(self, source: str, problems: list[str]):
        self.source = source
        self.problems = problems
        self.lines = [p if p.startswith(f"{source}:") else f"{source}: {p}" for p in problems]
        super().__init__("\n".join(self.lines))


class _Object(dict):
    """A JSON object that remembers the keys it saw twice (json keeps only the last silently)."""

    duplicates: list[str]


def _object(pairs) -> _Object:
    obj = _Object(pairs)
    keys = [k for k, _ in pairs]
    obj.duplicates = sorted({k for k in keys if keys.count(k) > 1})
    return obj


def _reject_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def _duplicate_problems(value, path=()) -> list[str]:
    problems = []
    if isinstance(value, _Object):
        problems += [f"{format_path(path)}: duplicate key {k!r}" for k in value.duplicates]
        for k, v in value.items():
            problems += _duplicate_problems(v, path + (k,))
    elif isinstance(value, list):
        for k, v in enumerate(value):
            problems += _duplicate_problems(v, path + (k,))
    return problems


def parse(text: str, source: str):
    """The JSON value of text; one-line LayoutInvalid on a syntax error (with line:col)."""
    try:
        return json.loads(text, object_pairs_hook=_object, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise LayoutInvalid(source, [f"{source}:{exc.lineno}:{exc.colno}: invalid JSON: {exc.msg}"]) from None
    except ValueError as exc:  # NaN / Infinity
        raise LayoutInvalid(source, [f"invalid JSON: {exc}"]) from None


def read_document(path: str):
    """The parsed JSON value of a file (not yet validated)."""
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except FileNotFoundError:
        raise LayoutInvalid(path, ["no such file"]) from None
    except IsADirectoryError:
        raise LayoutInvalid(path, ["is a directory, not a layout file"]) from None
    except OSError as exc:
        raise LayoutInvalid(path, [f"cannot read: {exc.strerror}"]) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise LayoutInvalid(path, [f"not a JSON text: invalid UTF-8 at byte {exc.start}"]) from None
    return parse(text, path)


def validate(document, source: str) -> Layout:
    """The Layout of a parsed document, or LayoutInvalid listing every problem."""
    problems = _duplicate_problems(document) + schema_problems(document)
    if not problems:
        problems = semantic_problems(document)
    if problems:
        raise LayoutInvalid(source, problems)
    return Layout(document, source)


def load_layout(path: str) -> Layout:
    return validate(read_document(path), path)
