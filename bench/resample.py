"""Resampling speed: exact linear-light Voronoi area averaging of a frame against OpenCV INTER_AREA.

For each cell count (--cells, default 1024 = hw_layouts/quad1024.json and 16384 = 4 x 4 modules of
1024 cells made with `latpanel layout new` in a temporary directory; 256 is hw_layouts/hex256.json)
a Resampler for a --width x --height RGB frame (default 1920 x 1080, contain) is built once; figure:
the apply time per frame (best of --repeat), single thread. Reference, same run: cv2.resize(frame,
(k, k), interpolation=cv2.INTER_AREA), k = sqrt(cells), cv2.setNumThreads(1). ratio = ours / OpenCV
(goal <= 1). A second record per size gives linear=False (gamma-space averaging, as OpenCV does).
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from math import isqrt
from pathlib import Path

import numpy as np
from benchlib import best_of, emit, record

ROOT = Path(__file__).resolve().parents[1]
KNOWN = {256: ROOT / "hw_layouts" / "hex256.json", 1024: ROOT / "hw_layouts" / "quad1024.json"}


def layout_for(cells: int, tmp: Path) -> Path:
    if cells in KNOWN:
        return KNOWN[cells]
    per = cells // 16
    if cells % 16 or per & (per - 1):
        raise SystemExit(f"bench/resample.py: {cells} cells is not 16 x a power of two")
    path = tmp / f"bench{cells}.json"
    subprocess.run([sys.executable, "-m", "latpanel", "layout", "new", f"bench{cells}", "--cells", str(per),
                    "--modules", "4x4", "--module-size", "160x160", "-o", str(path)], check=True, cwd=ROOT,
                   capture_output=True)
    return path


def main() -> int:
    import cv2

    from latpanel.layout import load_layout
    from latpanel.resample import Resampler

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, nargs="+", default=[1024, 16384])
    ap.add_argument("--width", type=int, default=1920)
    ap.add_argument("--height", type=int, default=1080)
    ap.add_argument("--repeat", type=int, default=10)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    frame = np.random.default_rng(1).integers(0, 256, (args.height, args.width, 3), np.uint8)
    records = []
    with tempfile.TemporaryDirectory() as tmp:
        for cells in args.cells:
            k = isqrt(cells)
            if k * k != cells:
                raise SystemExit(f"bench/resample.py: {cells} cells is not a square number")
            layout = load_layout(str(layout_for(cells, Path(tmp))))
            ref = best_of(lambda: cv2.resize(frame, (k, k), interpolation=cv2.INTER_AREA), args.repeat)
            for linear in (True, False):
                r = Resampler(layout, args.width, args.height, linear=linear)
                t = best_of(lambda: r(frame), args.repeat)
                records.append(record(f"resample_{'linear' if linear else 'gamma'} {args.width}x{args.height}"
                                      f"->{cells} cells", t * 1e3, "ms",
                                      f"cv2.resize INTER_AREA to {k}x{k}", ref * 1e3, t / ref))
    emit(records, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
