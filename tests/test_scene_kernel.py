"""The C scene kernel (resample/scene_means.c through cell_sampling.CellSamples.native_means): each
cell's linear-light mean of the zone plate and of the checkerboard over its samples, against the
same means computed here from the samples' exact positions (CellSamples.samples()) with the scenes
written out in this file: Z2 and the sRGB curve from their definitions, the checkerboard's ray from
the camera model's stated axes (scenes.Camera's docstring), not from scenes.py. Then the kernel's
checkerboard against numpy's on the points where floating point is at its edges: rays grazing the
horizon, world coordinates beyond 2^53, infinities."""
import math
from pathlib import Path

import numpy as np
import pytest

from latpanel.cli import main
from latpanel.layout.load import load_layout
from latpanel.paper import cell_sampling, scenes
from latpanel.paper.cell_sampling import CellSamples
from latpanel.resample import native

ROOT = Path(__file__).resolve().parent.parent
# (layout, k): square and 2:1 panels (the zone plate's square fitted into a wider panel, black
# beside it), one module and several, and square16's odd k whose samples lie on cell boundaries
# (shares below 1)
CASES = [("hex256", 6), ("quad1024", 5), ("rect512", 8), ("square16", 5), ("square16", 12)]


@pytest.fixture(scope="module")
def layouts(tmp_path_factory):
    out = {name: load_layout(str(ROOT / "hw_layouts" / f"{name}.json")) for name in ("hex256", "quad1024", "rect512")}
    path = tmp_path_factory.mktemp("layouts") / "square16.json"
    assert main(["layout", "new", "square16", "--cells", "16", "--modules", "2x2", "--module-size", "100x100",
                 "-o", str(path)]) == 0
    out["square16"] = load_layout(str(path))
    return out


def srgb_decode(v):
    """IEC 61966-2-1."""
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def zone_plate_here(layout):
    """Z2(u, v) = (1 + sin(1600 (u^2 + v^2))) / 2 on the square of the panel's shorter side, centred
    (fit contain), (u, v) = (0, 0) at its bottom-left corner, u right and v up; black beside it."""
    pw, ph = layout.panel_mm
    side = min(pw, ph)
    x0, y0 = (pw - side) / 2, (ph - side) / 2

    def f(x, y):
        u, v = (x - x0) / side, (y - y0) / side
        inside = (u >= 0) & (u < 1) & (v >= 0) & (v < 1)
        return np.where(inside, 0.5 * (1 + np.sin(1600 * (u * u + v * v))), 0.0)

    return f


def checkerboard_here(layout, height=2.0, pitch_deg=scenes.Camera().pitch_deg, yaw_deg=30.0, fov_deg=60.0):
    """The panel as the screen (1 mm a pixel, screen y down from the top): the ray
    (sx - W/2) right + (H/2 - sy) up + f forward, f = (W/2) / tan(fov/2), from the eye 2 above the
    plane, meets it at t = height / -ray_y; the check [i, i+1) x [j, j+1) is 0.75 when i + j is even,
    else 0.25; 1 where the ray does not go down."""
    pw, ph = layout.panel_mm
    p, t = math.radians(pitch_deg), math.radians(yaw_deg)
    right = np.array([math.cos(t), 0.0, -math.sin(t)])
    up = np.array([math.sin(t) * math.sin(p), math.cos(p), math.cos(t) * math.sin(p)])
    fwd = np.array([math.sin(t) * math.cos(p), -math.sin(p), math.cos(t) * math.cos(p)])
    focal = (pw / 2) / math.tan(math.radians(fov_deg) / 2)

    def f(x, y):
        sx, sy = x, ph - y
        ray = (sx - pw / 2)[..., None] * right + (ph / 2 - sy)[..., None] * up + focal * fwd
        down = ray[..., 1] < 0
        tt = height / np.where(down, -ray[..., 1], 1.0)
        i, j = np.floor(tt * ray[..., 0]), np.floor(tt * ray[..., 2])
        return np.where(down, np.where((i + j) % 2 == 0, 0.75, 0.25), 1.0)

    return f


def means_here(s, layout, scene):
    cell, pts, share = s.samples()
    w, h = layout.size_mm
    n = layout.cells
    x, y = pts[:, 0] * (w / (n * s.den)), pts[:, 1] * (h / (n * s.den))
    lin = srgb_decode(scene(x, y))
    cells = layout.cells_total
    return np.bincount(cell, share * lin, cells) / np.bincount(cell, share, cells)


@pytest.mark.parametrize("name, k", CASES)
def test_the_zone_plate_kernel_is_the_mean_over_the_samples(layouts, name, k):
    layout = layouts[name]
    s = CellSamples(layout, k)
    got = s.native_means(cell_sampling.zone_plate_on_panel(layout))
    want = means_here(s, layout, zone_plate_here(layout))
    # the kernel reads decode(Z2) from a table of 4096 steps a period with linear interpolation
    assert np.abs(got - want).max() < 2e-6
    assert got.std() > 0.01  # the rings are there, not a constant


@pytest.mark.parametrize("name, k", CASES)
def test_the_checkerboard_kernel_is_the_mean_over_the_samples(layouts, name, k):
    layout = layouts[name]
    s = CellSamples(layout, k)
    got = s.native_means(cell_sampling.checkerboard_on_panel(layout))
    want = means_here(s, layout, checkerboard_here(layout))
    # the two compute the ray in different orders; a sample within rounding of a check line may
    # fall on the other side, moving its cell by one sample's share (<= 0.5 of the light range / k²)
    diff = np.abs(got - want)
    one_sample = (srgb_decode(0.75) - srgb_decode(0.25)) / (k * k)
    assert (diff < 1e-12).mean() > 0.98 and diff.max() <= 2 * one_sample + 1e-12
    sky = means_here(s, layout, lambda x, y: (checkerboard_here(layout)(x, y) == 1.0).astype(float))
    assert (got[sky == 1] == 1).all() and (sky == 1).any() and (sky == 0).any()  # the horizon is on the panel


def test_the_checkerboard_kernel_agrees_with_numpy_where_floating_point_breaks_down(layouts):
    """Points at and just under the horizon (rays parallel to the plane: t up to infinity, world
    coordinates beyond 2^53 where every double is an integer, inf and NaN), through lr_scene_points,
    against scenes.checkerboard evaluated by numpy on the same points: equal to the last bit."""
    layout = layouts["quad1024"]
    pw, ph = layout.panel_mm
    horizon = ph - scenes.Camera().horizon_y(pw, ph)  # panel y of the horizon
    ys = horizon - np.concatenate([[0.0], np.logspace(-16, 1, 200), -np.logspace(-16, 1, 50)])
    ys = np.concatenate([ys, np.nextafter(horizon, -np.inf) - np.arange(64) * np.spacing(horizon)])
    x, y = np.meshgrid(np.linspace(0, pw, 37), ys)
    x, y = x.ravel(), y.ravel()
    # the default camera, and one so high above the plane that the world coordinates overflow to
    # infinity (and inf - inf to NaN) wherever the ray is not nearly vertical
    for camera in (scenes.Camera(), scenes.Camera(height=1e308)):
        scene = cell_sampling.checkerboard_on_panel(layout, camera)
        total = kernel_points(scene, x, y)
        with np.errstate(all="ignore"):
            want = np.asarray(scene(x, y), np.float64)
        lin = {0.75: scene.param[13], 0.25: scene.param[14], 1.0: scene.param[15]}
        assert np.array_equal(total, np.vectorize(lin.get)(want))
        # the set reaches the regimes meant: beyond 2^53 in world units, and both checks there
        d = np.array([x * g[0] + (ph - y) * g[1] + g[2] for g in zip(*scene.param[0:9].reshape(3, 3))])
        with np.errstate(all="ignore"):
            far = np.abs(camera.height / -d[1] * d[0])
        if camera.height > 1e300:  # rays down overflow: inf or NaN parity, the dark check, as numpy
            assert np.isinf(far[d[1] < 0]).mean() > 0.9
        else:
            assert (far[d[1] < 0] > 2 ** 53).any() and {scene.param[13], scene.param[14]} <= set(total[d[1] < 0])


def kernel_points(scene, x, y):
    """lr_scene_points on each point alone (share 1)."""
    n = len(x)
    total, weight = np.zeros(n), np.zeros(n)
    xy = np.ascontiguousarray(np.stack([x, y], axis=1))
    cells, ones = np.arange(n, dtype=np.int32), np.ones(n)  # held: ctypes keeps only the addresses
    native.library().lr_scene_points(cell_sampling.CHECKERBOARD, scene.param.ctypes.data, None, xy.ctypes.data,
                                     ones.ctypes.data, cells.ctypes.data, n, total.ctypes.data, weight.ctypes.data)
    assert (weight == 1).all()
    return total


def test_the_kernel_and_the_numpy_reference_give_the_same_codes(layouts):
    layout = layouts["hex256"]
    s = CellSamples(layout, 9)
    for place in (cell_sampling.zone_plate_on_panel, cell_sampling.checkerboard_on_panel):
        scene = place(layout)
        c = cell_sampling.box_filtered(s, scene)
        ref = cell_sampling.box_filtered(s, scene, native=False)
        assert np.abs(c.astype(int) - ref).max() <= 1 and (c == ref).mean() > 0.99
