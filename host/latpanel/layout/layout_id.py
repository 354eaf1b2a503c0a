"""The layout id: a stable 32-bit hash of what the hardware is, not of how the file is written.

Canonical form: the document without `description` and `led`, the demux map expanded to its explicit
table and modules.order to its explicit list, integral floats written as integers (160.0 == 160),
serialized with sorted keys and no whitespace. So reformatting, key order, the description, and
writing a rule instead of its equivalent table never change the id; any change to what the firmware
and the host's picture mapping depend on does.

`led` (the LED part, footprint and package size) is left out: the id is what a firmware image and a
board must agree on, and neither the firmware nor the host's resampling reads the LED part, so a
pin-compatible substitute LED must not make built firmware refuse the board. Its effect on the PCB
(placement files, the overhang warning) does not need an id.
"""
from __future__ import annotations

import hashlib
import json

NOT_IN_ID = ("description", "led")  # free text, and the LED part (see above)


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
    canon = {k: v for k, v in doc.items() if k not in NOT_IN_ID}
    canon["demux_map"] = {"table": [list(e) for e in table]}
    canon["modules"] = dict(doc["modules"], order=[list(p) for p in order])
    return json.dumps(_normalize(canon), sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def layout_id(canonical: str) -> str:
    """First 32 bits of SHA-256 of the canonical form, as 8 lowercase hex digits."""
    return hashlib.sha256(canonical.encode("ascii")).hexdigest()[:8]
