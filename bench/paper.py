"""`latpanel paper` (issue 17): how long the paper's figures take, against the plainest rendering of
the same samples, measured in the same run.

Reference: Fig. 6's 512 x 512 x 4 samples rendered with plain numpy point evaluation: jittered
points over the screen, Z2 evaluated at each, averaged per pixel by np.bincount (a box filter, no
B-spline splatting, no pattern construction: the least a renderer can do with those samples).
Figures (best of --repeat):
- fig6: latpanel.paper.zoneplate_figure.fig6 in this process (three patterns of 2^20 samples, the
  cubic B-spline splatted over 16 pixels each, the exact converged image, the measures);
- paper_all: the whole `latpanel paper all -o TMP` command in its own process, at --size /
  --max-spp / --fig13-size (the defaults are the command's);
- pattern_build: building `pattern:zoneplate` and `pattern:checkerboard-perspective` for a layout
  by supersampling each cell with the layout's lattice, refined (latpanel.paper.cell_sampling: the
  sample points' geometry, then the C evaluation), cold (no cached sample points) and warm (the
  sample points from their cache), against what the zone plate's source did before, measured in the
  same run: the scene drawn as a 2048 x 2048 raster and area-resampled onto the cells, cold (its
  operator built) and warm (its operator from the operator cache); the sample points' geometry
  alone (CellSamples built, k = default_k); and the evaluation alone in ns per sample, the C kernel
  against the numpy reference on the same samples.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from benchlib import best_of, emit, record

ROOT = Path(__file__).resolve().parents[1]


def plain_numpy(size: int = 512, spp: int = 4, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    side = size * int(round(spp ** 0.5))
    j, i = np.mgrid[0:side, 0:side]
    x = (i + rng.random(i.shape)) * (size / side)
    y = (j + rng.random(j.shape)) * (size / side)
    z = 0.5 * (1.0 + np.sin(1600.0 * ((x / size) ** 2 + (y / size) ** 2)))
    pixel = (y.astype(np.int64) * size + x.astype(np.int64)).ravel()
    return (np.bincount(pixel, z.ravel(), size * size) / np.bincount(pixel, minlength=size * size)).reshape(size, size)


def pattern_build(layout_name: str, repeat: int) -> list[dict]:
    """Each per-cell pattern built cold (the sample points' geometry computed: an empty cache each
    time) and warm (the sample points read from the cache), against its scene drawn as a 2048^2
    raster and area-resampled onto the cells, the path `pattern:zoneplate` took before, cold (the
    area operator built) and warm (the operator read from its cache). The C library is built before
    anything is timed."""
    from latpanel.layout.load import load_layout
    from latpanel.layout.shipped import resolve
    from latpanel.paper import cell_sampling
    from latpanel.paper.samples_cache import SamplesCache
    from latpanel.resample import Resampler, srgb
    from latpanel.resample.cache import OperatorCache

    layout = load_layout(resolve(layout_name))
    k = cell_sampling.default_k(layout)
    t_geometry = best_of(lambda: cell_sampling.CellSamples(layout, k), repeat)
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        fresh = iter(range(10 ** 6))
        warm_samples, warm_ops = SamplesCache(Path(tmp) / "samples"), OperatorCache(Path(tmp) / "operators")
        for pattern, place, raster in (("zoneplate", cell_sampling.zone_plate_on_panel, _zone_plate_raster),
                                       ("checkerboard-perspective", cell_sampling.checkerboard_on_panel,
                                        lambda: _checkerboard_raster(layout))):
            def new(cache):
                cell_sampling.scene_cells(place, layout, cache=cache)

            def old(cache):
                picture = raster()
                Resampler(layout, picture.shape[1], picture.shape[0], fit="contain", cache=cache)(picture)

            new(warm_samples), old(warm_ops)  # builds the C library, fills both caches
            t_cold = best_of(lambda: new(SamplesCache(Path(tmp) / f"cold{next(fresh)}")), repeat)
            t_warm = best_of(lambda: new(warm_samples), repeat)
            if pattern == "zoneplate":
                out.append(record(f"cell_samples_geometry_{layout_name}", t_geometry * 1000, "ms",
                                  "the zoneplate's build with the sample points read from their cache, same run",
                                  t_warm * 1000, t_geometry / t_warm))
            t_old_cold = best_of(lambda: old(None), repeat)
            t_old_warm = best_of(lambda: old(warm_ops), repeat)
            # the evaluation alone, per sample: the C kernel against the numpy reference
            samples = cell_sampling.CellSamples(layout, cell_sampling.default_k(layout))
            scene = place(layout)
            count = len(samples.samples()[0])
            t_c = best_of(lambda: samples.native_means(scene), repeat)
            t_np = best_of(lambda: samples.means(lambda x, y: srgb.decode(scene(x, y))), repeat)
            out.append(record(f"pattern_{pattern}_evaluation_{layout_name}", t_c / count * 1e9, "ns/sample",
                              f"numpy (CellSamples.means) over the same {count} samples, same run",
                              t_np / count * 1e9, t_np / t_c))
            what = f"the {pattern} as a raster of 2048 pixels along the shorter side, area-resampled onto the cells"
            out += [record(f"pattern_{pattern}_build_cold_{layout_name}", t_cold * 1000, "ms",
                           f"{what} (operator built), same run", t_old_cold * 1000, t_old_cold / t_cold),
                    record(f"pattern_{pattern}_build_warm_{layout_name}", t_warm * 1000, "ms",
                           f"{what} (operator from its cache), same run", t_old_warm * 1000, t_old_warm / t_warm)]
    return out


def _zone_plate_raster() -> np.ndarray:
    """The 2048 x 2048 zone plate `pattern:zoneplate` used to be drawn as (rings' centre bottom-left)."""
    t = (np.arange(2048, dtype=np.float64) + 0.5) / 2048
    z = 0.5 * (1.0 + np.sin(1600.0 * (t[None, :] ** 2 + t[::-1, None] ** 2)))
    return np.repeat(np.round(z * 255).astype(np.uint8)[:, :, None], 3, axis=2)


def _checkerboard_raster(layout) -> np.ndarray:
    """The checkerboard of cell_sampling.checkerboard_on_panel drawn the same way: one point at each
    pixel's centre of a picture with the panel's aspect and 2048 pixels along its shorter side, the
    resolution default_k matches (4096 x 2048 on a 2:1 panel)."""
    from latpanel.paper import scenes

    pw, ph = layout.panel_mm
    w = h = 2048
    if pw > ph:
        w = round(2048 * pw / ph)
    else:
        h = round(2048 * ph / pw)
    f = scenes.checkerboard(w, h)
    z = f((np.arange(w) + 0.5)[None, :], (np.arange(h) + 0.5)[:, None])
    return np.repeat(np.round(z * 255).astype(np.uint8)[:, :, None], 3, axis=2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=256, help="latpanel paper --size (default 256)")
    ap.add_argument("--max-spp", type=int, default=64, help="latpanel paper --max-spp (default 64)")
    ap.add_argument("--fig6-size", type=int, default=512, help="Fig. 6's screen (default 512)")
    ap.add_argument("--fig13-size", type=int, default=1024, help="latpanel paper --fig13-size (default 1024)")
    ap.add_argument("--fig13-cells", default="256,1024,4096")
    ap.add_argument("--layouts", default="quad1024", help="layouts for pattern_build (default quad1024)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-all", action="store_true", help="leave out the whole `latpanel paper all` run")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from latpanel.paper.zoneplate_figure import fig6

    t_ref = best_of(lambda: plain_numpy(args.fig6_size), args.repeat)
    t_fig6 = best_of(lambda: fig6(args.fig6_size, 4), args.repeat)
    ref_name = f"plain numpy point evaluation of the same {args.fig6_size}^2 x 4 samples, same run"
    records = [record("paper_fig6", t_fig6, "s", ref_name, t_ref, t_fig6 / t_ref)]
    if not args.skip_all:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "latpanel", "paper", "all", "-o", tmp, "--size", str(args.size),
                            "--max-spp", str(args.max_spp), "--fig6-size", str(args.fig6_size),
                            "--fig13-size", str(args.fig13_size), "--fig13-cells", args.fig13_cells],
                           check=True, capture_output=True, cwd=ROOT, env={**__import__("os").environ,
                                                                            "LATPANEL_CACHE_DIR": tmp + "/cache"})
            t_all = time.perf_counter() - t0
        records.append(record("paper_all", t_all, "s", ref_name, t_ref, t_all / t_ref))
    for name in args.layouts.split(","):
        records += pattern_build(name, args.repeat)
    emit(records, args.json)


if __name__ == "__main__":
    main()
