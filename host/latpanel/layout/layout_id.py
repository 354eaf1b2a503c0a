"""The layout id: a stable 32-bit hash of what the hardware is, not of how the file is written.

Canonical form: the document without `description`, the demux map expanded to its explicit table and
modules.order to its explicit list, integral floats written as integers (160.0 == 160), serialized
with sorted keys and no whitespace. So reformatting, key order, the description, and writing a rule
instead of its equivalent table never change the id; any change to the hardware does.
"""
from __future__ import annotations

import hashlib
import json


def _normalize(value):
    if isinstance(value, float) and value.is_integer():
        return int(value)
    if isinstance(value, dict):
        return {k: _normalize(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_normalize(v) for v in value]
    return value


def canonical_form(doc: dict, table, order) -> str:
    """The canonical serialization of a valid document, given its expanded demux table and order."""
    canon = {k: v for k, v in doc.items() if k != "description"}
    canon["demux_map"] = {"table": [list(e) for e in table]}
    canon["modules"] = dict(doc["modules"], order=[list(p) for p in order])
    return json.dumps(_normalize(canon), sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def layout_id(canonical: str) -> str:
    """First 32 bits of SHA-256 of the canonical form, as 8 lowercase hex digits."""
    return hashlib.sha256(canonical.encode("ascii")).hexdigest()[:8]
