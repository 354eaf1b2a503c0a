"""Layout outputs on a large panel: `layout show` and `layout export` (svg, kicad-pos) as whole commands.

A layout of --modules modules of --cells cells (default 2 x 2 x 4096 = 16384 cells, 640 x 640 mm) is made
with `latpanel layout new` in a temporary folder; then each figure is the best-of-k wall time of the
whole command, against `latpanel layout check` of the same file (the process start, the imports and
the loading and checking of the layout, which every one of them also does), all measured in this run:
- layout_show: `layout show FILE -o x.png` at the default 4 px/mm; ratio = show / check.
- layout_export_svg_walls: `layout export FILE --format svg` (the one-piece grid); ratio = export / check.
- layout_export_svg_outlines: the same with --style outlines; ratio = export / check.
- layout_export_kicad_pos: `layout export FILE --format kicad-pos` (after adding an "led"); ratio = export / check.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from benchlib import best_of, emit, record


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=4096, help="cells per module (default 4096)")
    ap.add_argument("--modules", default="2x2")
    ap.add_argument("--module-size", default="320x320")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    latpanel = str(Path(sys.executable).with_name("latpanel"))
    with tempfile.TemporaryDirectory() as tmp:
        layout = Path(tmp) / "big.json"
        subprocess.run([latpanel, "layout", "new", "big", "--cells", str(args.cells), "--modules", args.modules,
                        "--module-size", args.module_size, "-o", str(layout)], check=True, capture_output=True)
        doc = json.loads(layout.read_text())
        doc["led"] = {"part": "FM-B2020RGBA-HG", "footprint": "LED_SMD:LED_Cree-PLCC4_2x2mm_CW", "package_mm": [2, 2]}
        layout.write_text(json.dumps(doc))
        cells = doc["module"]["cells"] * doc["modules"]["grid"][0] * doc["modules"]["grid"][1]

        def run(*argv):
            return lambda: subprocess.run([latpanel, "layout", *argv], check=True, capture_output=True)

        check = best_of(run("check", str(layout)), args.repeat)
        figures = {
            "layout_show": run("show", str(layout), "-o", str(Path(tmp) / "x.png")),
            "layout_export_svg_walls": run("export", str(layout), "--format", "svg", "-o", str(Path(tmp) / "w.svg")),
            "layout_export_svg_outlines": run("export", str(layout), "--format", "svg", "--style", "outlines",
                                              "-o", str(Path(tmp) / "o.svg")),
            "layout_export_kicad_pos": run("export", str(layout), "--format", "kicad-pos",
                                           "-o", str(Path(tmp) / "x.pos")),
        }
        records = []
        for name, fn in figures.items():
            seconds = best_of(fn, args.repeat)
            records.append(record(f"{name} cells={cells}", seconds, "s", "latpanel layout check of the same file",
                                  check, seconds / check))
    emit(records, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
