"""Area resampling against a supersampled reference, fit modes, orientation, linear light, operator."""
from pathlib import Path

import numpy as np
import pytest

from latpanel.layout import geometry, load_layout
from latpanel.resample import Resampler
from latpanel.resample import srgb
from latpanel.resample.fit import apply

ROOT = Path(__file__).resolve().parents[1]
LAYOUTS = {n: load_layout(str(ROOT / "hw_layouts" / f"{n}.json")) for n in ("hex256", "rect512")}


def cell_polys_px(r):
    mm = r._mm_per_unit
    return [apply(r.matrix, np.array([[float(x), float(y)] for x, y in p]) * mm) for p in geometry.cells(r.layout)]


def reference(r, image, sub=16):
    """Supersampled area average: sub x sub samples per pixel, point-in-polygon per cell."""
    h, w = image.shape[:2]
    vals = srgb.decode(image / 255.0) if r.linear else image.astype(float)
    out = np.zeros((r.cells, 3))
    for k, p in enumerate(cell_polys_px(r)):
        if (p[1] - p[0])[0] * (p[2] - p[1])[1] - (p[1] - p[0])[1] * (p[2] - p[1])[0] < 0:
            p = p[::-1]
        lo = np.clip(np.floor(p.min(0)), 0, [w, h]).astype(int)
        hi = np.clip(np.ceil(p.max(0)), 0, [w, h]).astype(int)
        if (hi <= lo).any():
            continue
        us = lo[0] + (np.arange((hi[0] - lo[0]) * sub) + 0.5) / sub
        vs = lo[1] + (np.arange((hi[1] - lo[1]) * sub) + 0.5) / sub
        U, V = np.meshgrid(us, vs)
        ins = np.ones(U.shape, bool)
        for a, b in zip(p, np.roll(p, -1, axis=0)):
            ins &= (b[0] - a[0]) * (V - a[1]) - (b[1] - a[1]) * (U - a[0]) >= 0
        pix = vals[V[ins].astype(int), U[ins].astype(int)]
        out[k] = pix.sum(0) / (sub * sub) / r.cell_area_px[k]
    return srgb.encode8(out) if r.linear else np.rint(out).astype(np.uint8)


def sharp_image(w, h):
    img = np.zeros((h, w, 3), np.uint8)
    img[: h // 3] = (255, 0, 0)
    img[:, w // 2:] = (0, 255, 255)
    yy, xx = np.mgrid[:h, :w]
    img[(xx - w / 3) ** 2 + (yy - h / 2) ** 2 < (h / 4) ** 2] = (255, 255, 255)
    return img


@pytest.mark.parametrize("name", ["hex256", "rect512"])
@pytest.mark.parametrize("kind", ["random", "sharp"])
@pytest.mark.parametrize("fit,linear", [("contain", True), ("cover", True), ("stretch", False)])
def test_area_matches_supersampled_reference(name, kind, fit, linear):
    w, h = 97, 61
    img = (np.random.default_rng(3).integers(0, 256, (h, w, 3), np.uint8) if kind == "random"
           else sharp_image(w, h))
    r = Resampler(LAYOUTS[name], w, h, fit=fit, linear=linear)
    got, ref = r(img).astype(int), reference(r, img).astype(int)
    assert np.abs(got - ref).max() <= 1


def test_operator_rows_sum_to_covered_area():
    lay = LAYOUTS["rect512"]
    for fit in ("contain", "cover", "stretch"):
        r = Resampler(lay, 50, 70, fit=fit)
        op = r.operator
        rows = [op.areas[a:b].sum() for a, b in zip(op.indptr[:-1], op.indptr[1:])]
        # covered area: the cell polygon clipped to the picture's rectangle, in mm^2
        pw, ph = lay.panel_mm
        inv = np.linalg.inv(r.matrix)
        corners = apply(inv, np.array([[0, 0], [50, 0], [50, 70], [0, 70]]))
        x0, y0 = np.clip(corners.min(0), 0, None)
        x1, y1 = np.minimum(corners.max(0), [pw, ph])
        mm = r._mm_per_unit
        for k, p in enumerate(geometry.cells(lay)):
            q = np.array([[float(x), float(y)] for x, y in p]) * mm
            for axis, bound, keep in ((0, x0, 1), (0, x1, -1), (1, y0, 1), (1, y1, -1)):
                q = clip(q, axis, bound, keep)
            area = 0.0 if len(q) < 3 else 0.5 * abs(np.dot(q[:, 0], np.roll(q[:, 1], -1)) - np.dot(np.roll(q[:, 0], -1), q[:, 1]))
            assert rows[k] == pytest.approx(area, rel=1e-9, abs=1e-9), (fit, k)


def clip(q, axis, bound, keep):
    out = []
    for a, b in zip(q, np.roll(q, -1, axis=0)):
        ia, ib = keep * (a[axis] - bound) >= 0, keep * (b[axis] - bound) >= 0
        if ia:
            out.append(a)
        if ia != ib:
            t = (bound - a[axis]) / (b[axis] - a[axis])
            out.append(a + t * (b - a))
    return np.array(out).reshape(-1, 2)


def test_contain_letterbox_is_black_and_cover_crops():
    lay = LAYOUTS["hex256"]  # square panel, wide picture: bands above and below
    img = np.full((40, 160, 3), 255, np.uint8)
    out = Resampler(lay, 160, 40, fit="contain")(img)
    cy = np.array([float(y) for _, y in geometry.centres(lay)]) * lay.size_mm[1] / lay.cells
    ph = lay.panel_mm[1]
    assert (out[(cy < ph * 0.3) | (cy > ph * 0.7)] == 0).all()
    assert (out[(cy > ph * 0.45) & (cy < ph * 0.55)] == 255).all()
    # cover: only the central square of the picture is shown; its outer columns never reach the panel
    img2 = np.zeros((40, 160, 3), np.uint8)
    img2[:, :55] = 255
    img2[:, 105:] = 255
    assert (Resampler(lay, 160, 40, fit="cover")(img2) == 0).all()
    assert (Resampler(lay, 160, 40, fit="stretch")(img2) > 0).any()


@pytest.mark.parametrize("rotate", [0, 90, 180, 270])
@pytest.mark.parametrize("mirror", [None, "h", "v"])
def test_single_bright_pixel_lands_in_expected_cell(rotate, mirror):
    import cv2

    lay = LAYOUTS["hex256"]
    w, h = 32, 32
    img = np.zeros((h, w, 3), np.uint8)
    img[3, 5] = 255  # near the top-left
    out = Resampler(lay, w, h, rotate=rotate, mirror=mirror, linear=False)(img)
    # the expected spot: turn the picture itself, then find the pixel
    turned = {0: img, 90: cv2.rotate(img, cv2.ROTATE_90_CLOCKWISE), 180: cv2.rotate(img, cv2.ROTATE_180),
              270: cv2.rotate(img, cv2.ROTATE_90_COUNTERCLOCKWISE)}[rotate]
    if mirror == "h":
        turned = turned[:, ::-1]
    elif mirror == "v":
        turned = turned[::-1]
    j, i = np.argwhere(turned[..., 0])[0]
    s = lay.panel_mm[0] / w
    spot = np.array([(i + 0.5) * s, lay.panel_mm[1] - (j + 0.5) * s])
    c = np.array([[float(x), float(y)] for x, y in geometry.centres(lay)]) * lay.size_mm[0] / lay.cells
    lit = np.argmax(out[:, 0])
    assert out[lit, 0] > 0
    assert lit == np.argmin(((c - spot) ** 2).sum(1))
    same = Resampler(lay, w, h, linear=False)(np.ascontiguousarray(turned))
    assert np.abs(same.astype(int) - out).max() <= 1


def test_linear_light_checkerboard():
    lay = LAYOUTS["hex256"]
    img = ((np.indices((640, 640)).sum(0) % 2) * 255).astype(np.uint8)[..., None].repeat(3, 2)
    lin = Resampler(lay, 640, 640, fit="stretch")(img)
    gam = Resampler(lay, 640, 640, fit="stretch", linear=False)(img)
    assert np.abs(lin.astype(int) - 188).max() <= 1
    assert np.abs(gam.astype(int) - 128).max() <= 1


def test_nearest_takes_pixel_under_centre():
    lay = LAYOUTS["rect512"]
    w, h = 64, 32
    img = np.random.default_rng(5).integers(0, 256, (h, w, 3), np.uint8)
    out = Resampler(lay, w, h, fit="stretch", mode="nearest")(img)
    n = lay.cells
    c = np.array([[float(x), float(y)] for x, y in geometry.centres(lay)])
    u = np.floor(c[:, 0] / (lay.grid[0] * n) * w).astype(int)
    v = np.floor((1 - c[:, 1] / (lay.grid[1] * n)) * h).astype(int)
    assert (out == img[v, u]).all()
