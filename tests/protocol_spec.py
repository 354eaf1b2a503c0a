"""protocol/vectors/generate.py (the spec as code) loaded as a module, for the tests that hold the
codecs, the decoder and SPEC.md against it."""
from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def generate_module():
    spec = importlib.util.spec_from_file_location("generate", ROOT / "protocol/vectors/generate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
