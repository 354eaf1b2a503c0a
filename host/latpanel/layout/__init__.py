"""Hardware layout files: one strict JSON document per panel (the board is data).

load_layout(path) reads, validates and returns a Layout; LayoutInvalid lists every problem.
See hw_layouts/schema/layout.schema.json for the format and its coordinate conventions.
"""
from .load import LayoutInvalid, load_layout, validate
from .model import Layout

__all__ = ["Layout", "LayoutInvalid", "load_layout", "validate"]
