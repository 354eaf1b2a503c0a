#!/usr/bin/env python3
"""Runs the display benchmarks (lp_bench_display_<layout>) and prints one JSON object:
{"layouts": [per-layout object of the benchmark, plus "instructions_per_submit" and
"instructions_per_dither_refresh" from valgrind --tool=callgrind when valgrind is installed]}.

instructions_per_submit: host (x86-64, -O2) instructions of one lp_display_submit (copy, LUT,
demux, bit planes, power estimate); instructions_per_dither_refresh: one lp_display_poll with
dithering on (a whole re-conversion). Stdlib only.

Usage: bench_display.py BUILD_DIR [--iterations N] [--sck-hz HZ]
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import re
import shutil
import subprocess
import tempfile


def callgrind(exe, mode, function, iterations, extra):
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "cg.out")
        subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", f"--toggle-collect={function}",
                        exe, "--mode", mode, "--iterations", str(iterations), *extra],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        with open(out, encoding="utf-8") as f:
            text = f.read()
    m = re.search(r"^(?:totals|summary):\s*(\d+)", text, re.M)
    return int(m.group(1)) if m else None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("build")
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--sck-hz", type=int)
    args = ap.parse_args()
    extra = ["--sck-hz", str(args.sck_hz)] if args.sck_hz else []
    exes = sorted(glob.glob(os.path.join(args.build, "lp_bench_display_*")))
    if not exes:
        raise SystemExit(f"no lp_bench_display_* in {args.build} (build target bench_display_programs)")
    layouts = []
    for exe in exes:
        res = json.loads(subprocess.run([exe, *extra], check=True, capture_output=True, text=True).stdout)
        if shutil.which("valgrind"):
            n = args.iterations
            # n submits; in dither mode n polls that each re-convert (the first poll after the
            # submit finds its buffer not yet taken and does nothing)
            sub = callgrind(exe, "submit", "lp_display_submit", n, extra)
            dit = callgrind(exe, "dither", "lp_display_poll", n, extra)
            res["instructions_per_submit"] = sub // n if sub else None
            res["instructions_per_dither_refresh"] = dit // n if dit else None
        layouts.append(res)
    print(json.dumps({"layouts": layouts}))


if __name__ == "__main__":
    main()
