"""Structural validation against hw_layouts/schema/layout.schema.json, with messages `PATH: message`.

jsonschema's own messages are long and name schema internals; each keyword the schema uses gets a
short message about the document instead. "integer" is strict: 256.0 and true are not integers.
"""
from __future__ import annotations

import json
import os
from functools import lru_cache
from pathlib import Path

from ..resources import data_path
from .jsonpath import format_path

SCHEMA_PATH = data_path("hw_layouts", "schema", "layout.schema.json")

_TYPE_NAMES = {
    "object": "an object", "array": "an array", "string": "a string", "integer": "an integer",
    "number": "a number", "boolean": "a boolean", "null": "null",
}


@lru_cache(maxsize=1)
def validator():
    from jsonschema import Draft202012Validator, validators

    def strict_int(_checker, value) -> bool:
        return isinstance(value, int) and not isinstance(value, bool)

    checker = Draft202012Validator.TYPE_CHECKER.redefine("integer", strict_int)
    cls = validators.extend(Draft202012Validator, type_checker=checker)
    return cls(json.loads(SCHEMA_PATH.read_text(encoding="utf-8")))


def show(value) -> str:
    """A value as it looks in the document, shortened."""
    text = json.dumps(value, ensure_ascii=False)
    return text if len(text) <= 40 else text[:37] + "..."


def _range(schema: dict) -> str:
    lo = schema.get("minimum", schema.get("exclusiveMinimum"))
    hi = schema.get("maximum", schema.get("exclusiveMaximum"))
    if hi is None:
        return f"must be greater than {lo}" if "exclusiveMinimum" in schema else f"must be at least {lo}"
    if lo is None:
        return f"must be less than {hi}" if "exclusiveMaximum" in schema else f"must be at most {hi}"
    left = "(" if "exclusiveMinimum" in schema else "["
    right = ")" if "exclusiveMaximum" in schema else "]"
    return f"is outside {left}{lo}, {hi}{right}"


def _messages(error) -> list[str]:
    value, schema, kw = error.instance, error.schema, error.validator
    if kw == "additionalProperties":
        return [f"unknown key {k!r}" for k in value if k not in schema.get("properties", {})]
    if kw == "required":
        # jsonschema reports each missing key separately; schema_problems drops the repeats
        return [f"missing key {k!r}" for k in error.validator_value if k not in value]
    if kw == "type":
        want = error.validator_value
        names = " or ".join(_TYPE_NAMES[t] for t in (want if isinstance(want, list) else [want]))
        return [f"expected {names}, got {show(value)}"]
    if kw == "enum":
        return [f"{show(value)} is not one of {', '.join(show(a) for a in error.validator_value)}"]
    if kw == "const":
        return [f"expected {show(error.validator_value)}, got {show(value)}"]
    if kw in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"):
        return [f"{show(value)} {_range(schema)}"]
    if kw in ("minItems", "maxItems"):
        lo, hi = schema.get("minItems"), schema.get("maxItems")
        want = f"exactly {lo}" if lo == hi else (f"at least {lo}" if kw == "minItems" else f"at most {hi}")
        return [f"expected {want} items, got {len(value)}"]
    if kw in ("minProperties", "maxProperties"):
        return [f"needs exactly one of {', '.join(repr(k) for k in schema['properties'])}, got {len(value)}"]
    if kw == "pattern":
        return [f"{show(value)} does not match {error.validator_value}"]
    return [error.message]


def schema_problems(document) -> list[str]:
    """Every structural problem of the document, `PATH: message`, sorted by path.

    A document that passed once is remembered (an empty file named by the hash of the document,
    the schema, this module and the installed jsonschema, in the user cache folder), so the next
    run skips the validator and the 0.1 s it takes to import: `latpanel stream` starts faster."""
    key = _passed_key(document)
    if key is not None and _passed_file(key).exists():
        return []
    problems = _validate(document)
    if not problems and key is not None:
        _remember(key)
    return problems


def _passed_key(document) -> str | None:
    import hashlib
    from importlib.util import find_spec

    try:
        spec = find_spec("jsonschema")
        installed = os.stat(spec.origin) if spec and spec.origin else None
        text = json.dumps(document, sort_keys=True, separators=(",", ":"), allow_nan=False)
    except (OSError, ValueError, TypeError):
        return None
    h = hashlib.sha256()
    for part in (text.encode(), SCHEMA_PATH.read_bytes(), Path(__file__).read_bytes(),
                 f"{installed.st_size if installed else 0}:{installed.st_mtime_ns if installed else 0}".encode()):
        h.update(hashlib.sha256(part).digest())
    return h.hexdigest()


def _passed_file(key: str) -> Path:
    from ..user_cache import cache_root

    return cache_root() / "valid-layouts" / key


def _remember(key: str) -> None:
    path = _passed_file(key)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.touch()
    except OSError:
        pass  # a cache that cannot be written only costs the next run the validator's time


def _validate(document) -> list[str]:
    problems: dict[str, None] = {}  # ordered set
    errors = sorted(validator().iter_errors(document), key=lambda e: [_sort_key(p) for p in e.absolute_path])
    for error in errors:
        for message in _messages(error):
            problems[f"{format_path(error.absolute_path)}: {message}"] = None
    return list(problems)


def _sort_key(part):
    return (0, part, "") if isinstance(part, int) else (1, 0, part)


def limit(*path: str, key: str = "maximum"):
    """A bound the schema sets, e.g. limit("module", "cells") -> 65536: commands check their options
    against the schema's own numbers before any work (`layout new` before its search)."""
    node = json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))
    for name in path:
        node = node["properties"][name]
    if node.get("type") == "array":
        node = node["items"]
    return node[key]
