"""JSON paths as messages show them: module.lattice.shift[0]; the document itself is (root)."""
from __future__ import annotations


def format_path(parts) -> str:
    text = ""
    for part in parts:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text or "(root)"
