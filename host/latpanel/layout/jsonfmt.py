"""Writing layout documents readably: objects indented, arrays of scalars (and rows of tables) inline."""
from __future__ import annotations

import json


def _inline(value) -> bool:
    return not isinstance(value, (dict, list)) or (
        isinstance(value, list) and all(not isinstance(v, (dict, list)) for v in value))


def dumps(value, indent: int = 0) -> str:
    pad, inner = "  " * indent, "  " * (indent + 1)
    if _inline(value):
        return json.dumps(value, ensure_ascii=False, separators=(", ", ": "))
    if isinstance(value, list):
        return "[\n" + ",\n".join(inner + dumps(v, indent + 1) for v in value) + "\n" + pad + "]"
    items = [f"{inner}{json.dumps(k)}: {dumps(v, indent + 1)}" for k, v in value.items()]
    return "{\n" + ",\n".join(items) + "\n" + pad + "}"
