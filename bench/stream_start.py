"""How long `latpanel stream` takes to start: the first run (operator built) and a repeated one
(operator read from the on-disk cache), and the operator build itself against what it replaced.

For each layout (hw_layouts/quad1024.json, and a layout of 4 modules of --big-cells cells, default
4096 = 16384 cells, made with `latpanel layout new` in a temporary folder) and a --width x --height
PNG (default 1920 x 1080), with LATPANEL_CACHE_DIR in a temporary folder. Commands run with their
bytecode compiled once beforehand (PYTHONPYCACHEPREFIX in the temporary folder, whatever
PYTHONDONTWRITEBYTECODE says), as an installed package has it. Figures (best of --repeat):
- stream_start_first: the wall time of `latpanel stream PNG --port sim://LAYOUT --layout LAYOUT
  --frames 1 --keep` with the cache emptied before each run (goal on quad1024 at 1080p: < 1 s);
- stream_start_repeated: the same with the operator in the cache (goal: < 0.5 s);
  reference for both: a bare `python -c "import numpy, cv2"`; ratio = command / bare start.
- operator_cached: in the process, Resampler(layout, w, h, cache=...) with the operator on disk;
  reference: the same built (no cache); ratio = cached / built.
- operator_build: Resampler(layout, w, h) built (integer geometry, coverage.c); reference, measured
  once: the Fraction geometry (tests/geometry_reference.py) and the numpy coverage it replaced;
  ratio = reference / build (times faster).
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from benchlib import best_of, emit, record

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # geometry_reference: the algorithm the build replaced


def make_big_layout(cells: int, tmp: Path) -> Path:
    path = tmp / f"big{4 * cells}.json"
    subprocess.run([sys.executable, "-m", "latpanel", "layout", "new", f"big{4 * cells}", "--cells", str(cells),
                    "--modules", "2x2", "--module-size", "320x320", "-o", str(path)],
                   check=True, capture_output=True, cwd=ROOT)
    return path


def old_build(layout, w: int, h: int) -> float:
    """Seconds the operator took before: Fraction cells, numpy closed-form coverage."""
    from geometry_reference import cells as fraction_cells

    from latpanel.resample.coverage import coverage
    from latpanel.resample.fit import apply, panel_to_source

    t0 = time.perf_counter()
    m = panel_to_source(layout.panel_mm, w, h)
    mm = np.array(layout.size_mm) / layout.cells
    polys = [apply(m, np.array([[float(x), float(y)] for x, y in p]) * mm) for p in fraction_cells(layout)]
    coverage(polys, w, h)
    return time.perf_counter() - t0


def measure(name: str, layout_path: Path, picture: Path, tmp: Path, args) -> list[dict]:
    from latpanel.layout.load import load_layout
    from latpanel.resample import Resampler
    from latpanel.resample.cache import OperatorCache

    w, h = args.width, args.height
    cache_dir = tmp / f"cache-{name}"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env.update(LATPANEL_CACHE_DIR=str(cache_dir), PYTHONPYCACHEPREFIX=str(tmp / "pycache"))
    bare_cmd = [sys.executable, "-c", "import numpy, cv2"]
    cmd = [sys.executable, "-m", "latpanel", "stream", str(picture), "--port", f"sim://{layout_path}",
           "--layout", str(layout_path), "--frames", "1", "--keep"]

    def first():
        shutil.rmtree(cache_dir, ignore_errors=True)
        subprocess.run(cmd, check=True, capture_output=True, env=env)

    for warm_up in (cmd, bare_cmd):  # compiles the bytecode
        subprocess.run(warm_up, check=True, capture_output=True, env=env)
    t_first = best_of(first, args.repeat)
    t_repeated = best_of(lambda: subprocess.run(cmd, check=True, capture_output=True, env=env), args.repeat)
    bare = best_of(lambda: subprocess.run(bare_cmd, check=True, env=env), args.repeat)

    layout = load_layout(str(layout_path))
    cache = OperatorCache(tmp / f"inproc-{name}")
    Resampler(layout, w, h, cache=cache)  # stored
    t_cached = best_of(lambda: Resampler(layout, w, h, cache=cache), args.repeat)
    t_built = best_of(lambda: Resampler(layout, w, h), args.repeat)
    t_old = old_build(layout, w, h)
    size = f"{layout.cells_total} cells {w}x{h}"
    return [
        record(f"stream_start_first {name} {size}", t_first, "s", "python -c 'import numpy, cv2'", bare,
               t_first / bare),
        record(f"stream_start_repeated {name} {size}", t_repeated, "s", "python -c 'import numpy, cv2'", bare,
               t_repeated / bare),
        record(f"operator_cached {name} {size}", t_cached * 1e3, "ms", "operator built (no cache)", t_built * 1e3,
               t_cached / t_built),
        record(f"operator_build {name} {size}", t_built * 1e3, "ms",
               "Fraction geometry + numpy coverage (before)", t_old * 1e3, t_old / t_built),
    ]


def main() -> int:
    import cv2

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=1920)
    ap.add_argument("--height", type=int, default=1080)
    ap.add_argument("--big-cells", type=int, default=4096, help="cells per module of the 2x2 layout (default 4096)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    records = []
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        picture = tmp / "picture.png"
        u = np.linspace(0, 255, args.width)[None, :, None]
        v = np.linspace(0, 255, args.height)[:, None, None]
        cv2.imwrite(str(picture), np.broadcast_to(np.concatenate(
            [u + 0 * v, v + 0 * u, 255 - (u + v) / 2], axis=2), (args.height, args.width, 3)).astype(np.uint8))
        for name, path in (("quad1024", ROOT / "hw_layouts" / "quad1024.json"),
                           (f"big{4 * args.big_cells}", make_big_layout(args.big_cells, tmp))):
            records += measure(name, path, picture, tmp, args)
    emit(records, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
