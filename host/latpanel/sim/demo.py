"""`python -m latpanel.sim.demo` (what `make demo` runs): a picture streamed to the simulated panel
as a user does it, and the panel's picture beside the source.

Runs `latpanel sim --layout L --baud B --record R` in the background, reads its pty from the first
line it prints, runs `latpanel stream --port PTY --layout L --fit cover --keep PICTURE` (which
resamples the picture onto the cells, streams it and ends once it is on the LEDs), then ends the sim
with SIGTERM, as Ctrl-C would, and takes the last perceived frame from its record. Writes side by
side the source, the panel as the simulator perceived it, and a square-grid panel with the same
number of cells (the comparison of the paper's Fig. 13).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def resample_cells(layout, image_bgr: np.ndarray) -> np.ndarray:
    """(cells, 3) uint8 RGB: the area average of the picture over each cell, in linear light."""
    from ..resample import Resampler

    h, w = image_bgr.shape[:2]
    return Resampler(layout, w, h, fit="cover")(np.ascontiguousarray(image_bgr[:, :, ::-1]))


def square_grid(image_bgr: np.ndarray, cells: int, width: int, height: int) -> np.ndarray:
    """The picture on a square-pixel grid of about `cells` pixels of the panel's aspect, each the area
    average in linear light, drawn at width x height: what a conventional panel would show."""
    import cv2

    from ..resample import srgb
    from .output import fit_picture

    cols = max(1, round((cells * width / height) ** 0.5))
    rows = max(1, round(cells / cols))
    src = fit_picture(image_bgr, width, height)
    linear = cv2.LUT(src, srgb.DECODE_LUT)
    grid = srgb.encode8(cv2.resize(linear, (cols, rows), interpolation=cv2.INTER_AREA))
    return cv2.resize(grid, (width, height), interpolation=cv2.INTER_NEAREST)


def _cli() -> list[str]:
    return [sys.executable, "-m", "latpanel"]


def stream_through_the_cli(layout_path: str, image_path: str, record_path: str, baud: int,
                           timeout: float = 60.0) -> tuple[np.ndarray, str]:
    """What a user types: `latpanel sim` in the background (its pty from the first stdout line),
    `latpanel stream PICTURE --keep` into that pty, then SIGTERM for the sim, which writes its
    --record on the way out. Returns the last perceived frame (cells x 3 uint8, logical order)
    and the stream command's summary line. The sim is ended on every path."""
    import select
    import signal
    import subprocess

    from ..errors import RuntimeFailure

    sim = subprocess.Popen(_cli() + ["sim", "--layout", layout_path, "--baud", str(baud), "--record", record_path],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ready, _, _ = select.select([sim.stdout], [], [], timeout)
        pty = sim.stdout.readline().strip() if ready else ""
        if not pty.startswith("/dev/"):
            raise RuntimeFailure(f"latpanel sim printed no pty within {timeout:g} s: {pty!r}")
        r = subprocess.run(_cli() + ["stream", "--port", pty, "--layout", layout_path, "--fit", "cover",
                                     "--keep", "--timeout", str(int(timeout)), image_path],
                           capture_output=True, text=True, timeout=timeout * 2)
        if r.returncode != 0:
            raise RuntimeFailure(f"latpanel stream failed ({r.returncode}): {r.stderr.strip()}")
        summary = [" ".join(line.split()) for line in (r.stdout.strip() or r.stderr.strip()).splitlines()[-1:]] or [""]
        sim.send_signal(signal.SIGTERM)
        try:
            sim.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise RuntimeFailure(f"latpanel sim did not end within {timeout:g} s of SIGTERM") from None
        if sim.returncode not in (0, -signal.SIGTERM):
            raise RuntimeFailure(f"latpanel sim ended with {sim.returncode}: {sim.stderr.read().strip()}")
    finally:
        if sim.poll() is None:
            sim.kill()
            sim.wait()
    with np.load(record_path) as rec:
        shown = np.flatnonzero(rec["frame_ids"] >= 0)
        if not shown.size:
            raise RuntimeFailure(f"{record_path}: the panel showed no frame")
        return np.array(rec["cells"][shown[-1]], np.uint8), summary[0]


def main(argv=None) -> int:
    import cv2

    from ..errors import RuntimeFailure, UserError
    from ..layout.load import load_layout
    from .output import Pictures, beside, fit_picture, write_png

    ap = argparse.ArgumentParser(prog="python -m latpanel.sim.demo", description=__doc__.splitlines()[0])
    ap.add_argument("--layout", required=True, metavar="FILE", help="the panel's layout file")
    ap.add_argument("--image", required=True, metavar="FILE", help="the picture to show")
    ap.add_argument("-o", "--output", required=True, metavar="FILE.png", help="the picture to write")
    ap.add_argument("--baud", type=int, default=4_000_000, help="simulated UART baud rate (default 4000000)")
    ap.add_argument("--scale", type=float, default=2.0, help="picture scale, px per mm (default 2)")
    args = ap.parse_args(argv)
    try:
        layout = load_layout(args.layout)
        image = cv2.imread(args.image, cv2.IMREAD_COLOR)
        if image is None:
            raise UserError(f"{args.image}: not a readable picture")
        cells = resample_cells(layout, image)
        record = str(Path(args.output).with_suffix(".npz"))
        perceived, summary = stream_through_the_cli(args.layout, args.image, record, args.baud)
        pictures = Pictures(layout, args.scale)
        panel = pictures.compose(perceived)
        width, height = pictures.painter.size
        source = fit_picture(image, width, height)
        grid = square_grid(image, layout.cells_total, width, height)
        write_png(args.output, beside(source, panel, grid, labels=[
            "source picture", f"simulated lattice panel: {layout.cells_total} Voronoi cells",
            f"square grid, {layout.cells_total} pixels"]))
    except (UserError, RuntimeFailure) as exc:
        print(f"latpanel sim demo: error: {exc}", file=sys.stderr)
        return exc.exit_status
    err = int(np.abs(perceived.astype(int) - cells.astype(int)).max())
    print(f"latpanel sim + latpanel stream at {args.baud} baud: {summary}; perceived vs sent: max difference "
          f"{err}/255 (LUT rounding); wrote {args.output} (the sim's record: {record})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
