"""The C resampling kernel (resample/kernel.c via native.py) against the numpy operator it replaces."""
from pathlib import Path

import numpy as np
import pytest

from latpanel.errors import RuntimeFailure
from latpanel.layout import load_layout
from latpanel.resample import Resampler, native

ROOT = Path(__file__).resolve().parents[1]
LAYOUTS = {n: load_layout(str(ROOT / "hw_layouts" / f"{n}.json")) for n in ("hex256", "quad1024")}


@pytest.mark.parametrize("name", ["hex256", "quad1024"])
@pytest.mark.parametrize("fit", ["contain", "cover"])
@pytest.mark.parametrize("linear", [True, False])
@pytest.mark.parametrize("size", [(320, 180), (123, 257)])
def test_kernel_matches_numpy_operator(name, fit, linear, size):
    w, h = size
    r = Resampler(LAYOUTS[name], w, h, fit=fit, linear=linear)
    rng = np.random.default_rng(w * 7 + h + linear)
    for img in (rng.integers(0, 256, (h, w, 3), np.uint8),
                np.full((h, w, 3), 255, np.uint8), np.zeros((h, w, 3), np.uint8)):
        got, ref = r(img).astype(int), r.apply_reference(img).astype(int)
        assert got.shape == (LAYOUTS[name].cells_total, 3)
        assert np.abs(got - ref).max() <= 1


def test_kernel_accepts_non_contiguous_image_and_does_not_modify_it():
    r = Resampler(LAYOUTS["hex256"], 64, 48)
    big = np.random.default_rng(1).integers(0, 256, (48, 128, 3), np.uint8)
    view = big[:, ::2]
    before = view.copy()
    assert np.abs(r(view).astype(int) - r.apply_reference(view).astype(int)).max() <= 1
    assert (view == before).all()


def test_encode_tables_give_nearest_code():
    from latpanel.resample import srgb
    lin = np.concatenate([np.linspace(0, 1, 100_001), srgb.DECODE_LUT.astype(float)])
    ref = srgb.encode8(lin)
    # the kernel's rule: a lower-bound guess from the 4096-bin table, then at most one step up
    guess, bound = native._GUESS, native._BOUND
    x = lin[lin < 1.0]
    c = guess[(x * native.ENC_BINS).astype(int)].astype(int)
    assert (c <= np.searchsorted(bound, x, side="right")).all()
    c += (c < 255) & (x >= bound[np.minimum(c, 254)])
    assert (c == np.searchsorted(bound, x, side="right")).all()
    c = np.concatenate([c, np.full((lin >= 1.0).sum(), 255)])
    ref = np.concatenate([ref[lin < 1.0], ref[lin >= 1.0]])
    assert np.abs(c - ref.astype(int)).max() <= 1
    assert (srgb.encode8(srgb.DECODE_LUT) == np.arange(256)).all()
    r = Resampler(LAYOUTS["hex256"], 32, 32, fit="stretch")
    for v in range(256):
        assert (r(np.full((32, 32, 3), v, np.uint8)) == v).all(), v


def test_build_failure_is_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setenv("LATPANEL_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with pytest.raises(RuntimeFailure, match="the resampling kernel needs a C compiler"):
        native.build_library()


def test_a_checkout_builds_the_kernel_from_its_sources_into_the_cache(monkeypatch, tmp_path):
    """Not the extension module an editable install may have compiled in place, which an edit of
    kernel.c would leave stale: the cache's build, named by the sources' digest."""
    monkeypatch.setenv("LATPANEL_CACHE_DIR", str(tmp_path / "cache"))
    lib = native.build_library()
    assert lib.parent.parent == tmp_path / "cache" / "native" and lib.name == "libresample.so"
    assert native.build_library() == lib


@pytest.mark.parametrize("size", [(16, 16), (12, 8), (1, 1)])
def test_pictures_smaller_than_a_cell_still_resample(size):
    # no pixel lies wholly inside any cell: no full-coverage runs at all, only partial pixels
    w, h = size
    r = Resampler(LAYOUTS["hex256"], w, h)
    img = np.random.default_rng(5).integers(0, 256, (h, w, 3), dtype=np.uint8)
    assert np.abs(r(img).astype(int) - r.apply_reference(img).astype(int)).max() <= 1
    white = r(np.full((h, w, 3), 255, np.uint8))
    assert white.max() == 255
