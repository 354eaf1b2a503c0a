"""The on-disk operator cache: a stored operator resamples exactly as a freshly built one, keys keep
geometries apart, broken files are rebuilt (never a crash), writes are atomic also with two
processes at once, the folder is trimmed oldest first, and `latpanel stream` reads it."""
import os
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from latpanel import npz_cache
from latpanel.layout import load_layout
from latpanel.resample import Resampler
from latpanel.resample import cache as cache_mod
from latpanel.resample.cache import OperatorCache
from latpanel.resample.operator import AreaOperator

ROOT = Path(__file__).resolve().parents[1]
HEX256 = ROOT / "hw_layouts" / "hex256.json"
LAYOUT = load_layout(str(HEX256))
W, H = 80, 60


def image(seed=1, w=W, h=H):
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), np.uint8)


def key(c, w=W, h=H, fit="contain", rotate=0, mirror=None):
    return c.key(LAYOUT, w, h, fit, rotate, mirror, "area")


def crafted(cells, w, h):
    """An operator no geometry gives: every cell is exactly pixel (0, 0)."""
    i32 = np.int32
    return AreaOperator(w, h, np.ones(cells), np.arange(cells, dtype=i32), np.zeros(cells, i32),
                        np.ones(cells, i32), np.zeros(0, i32), np.zeros(0, i32), np.zeros(0))


@pytest.mark.parametrize("linear", [True, False])
def test_a_stored_operator_resamples_exactly_as_a_built_one(tmp_path, linear):
    c = OperatorCache(tmp_path)
    assert c.load(key(c), LAYOUT.cells_total) is None
    built = Resampler(LAYOUT, W, H, linear=linear, cache=c)
    assert c.path(key(c)).is_file()
    loaded = c.load(key(c), LAYOUT.cells_total)
    for name, v in built._op.arrays().items():
        assert np.array_equal(v, loaded.arrays()[name]), name
    again = Resampler(LAYOUT, W, H, linear=linear, cache=c)
    plain = Resampler(LAYOUT, W, H, linear=linear)
    for seed in range(3):
        img = image(seed)
        assert np.array_equal(again(img), plain(img))
    assert np.array_equal(again.operator.pixels, plain.operator.pixels)
    assert np.array_equal(again.operator.areas, plain.operator.areas)


def test_every_part_of_the_key_names_another_file(tmp_path):
    c = OperatorCache(tmp_path)
    variants = [dict(), dict(w=81), dict(h=61), dict(fit="cover"), dict(rotate=90), dict(mirror="h")]
    paths = {c.path(key(c, **v)) for v in variants}
    assert len(paths) == len(variants)
    assert all(LAYOUT.layout_id in p.name for p in paths)
    assert c.key(LAYOUT, W, H, "contain", 0, None, "nearest") != key(c)
    for v in variants:
        args = {"w": W, "h": H, **v}
        Resampler(LAYOUT, args["w"], args["h"], fit=v.get("fit", "contain"), rotate=v.get("rotate", 0),
                  mirror=v.get("mirror"), cache=c)
    assert {p.name for p in tmp_path.iterdir()} == {p.name for p in paths}


def test_another_layout_with_the_same_file_name_is_not_taken(tmp_path):
    c = OperatorCache(tmp_path)
    Resampler(LAYOUT, W, H, cache=c)
    k = key(c)
    other = k[:-64] + "0" * 64  # same layout id and geometry in the name, another canonical form
    assert c.path(other) == c.path(k)
    assert c.load(other, LAYOUT.cells_total) is None
    assert c.load(k, LAYOUT.cells_total) is not None


def corruptions(path: Path):
    data = path.read_bytes()
    yield "truncated", data[: len(data) // 2]
    yield "empty", b""
    yield "garbage", os.urandom(len(data))
    middle = bytearray(data)
    middle[len(data) // 2] ^= 0xFF  # inside an array: the zip member's CRC no longer matches
    yield "flipped byte", bytes(middle)
    tail = bytearray(data)
    tail[-30] ^= 0xFF  # the zip directory at the end
    yield "broken directory", bytes(tail)


def test_broken_files_are_ignored_and_rebuilt(tmp_path):
    c = OperatorCache(tmp_path)
    Resampler(LAYOUT, W, H, cache=c)
    path = c.path(key(c))
    plain = Resampler(LAYOUT, W, H)
    img = image()
    for name, data in list(corruptions(path)):
        path.write_bytes(data)
        assert c.load(key(c), LAYOUT.cells_total) is None, name
        r = Resampler(LAYOUT, W, H, cache=c)
        assert np.array_equal(r(img), plain(img)), name
        assert c.load(key(c), LAYOUT.cells_total) is not None, name  # written again, whole


def test_a_readable_file_with_bad_indexes_is_rebuilt(tmp_path):
    c = OperatorCache(tmp_path)
    good = Resampler(LAYOUT, W, H)._op
    arrays = good.arrays()
    arrays["part_pix"] = arrays["part_pix"].copy()
    arrays["part_pix"][0] = W * H + 5  # would read past the frame
    c.store(key(c), AreaOperator(W, H, **arrays))
    assert c.load(key(c), LAYOUT.cells_total) is None
    img = image()
    assert np.array_equal(Resampler(LAYOUT, W, H, cache=c)(img), Resampler(LAYOUT, W, H)(img))
    # and one for another cell count or source size (a stale file under a reused name)
    c.store(key(c), crafted(LAYOUT.cells_total - 1, W, H))
    assert c.load(key(c), LAYOUT.cells_total) is None
    c.store(key(c), crafted(LAYOUT.cells_total, W * H * 1000, 1000))
    assert c.load(key(c), LAYOUT.cells_total) is None


def test_a_failed_write_leaves_no_file_and_only_warns(tmp_path, monkeypatch, capsys):
    c = OperatorCache(tmp_path)

    def refuse(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(npz_cache.os, "replace", refuse)
    img = image()
    r = Resampler(LAYOUT, W, H, cache=c)
    Resampler(LAYOUT, W, H, fit="cover", cache=c)
    assert np.array_equal(r(img), Resampler(LAYOUT, W, H)(img))
    assert list(tmp_path.iterdir()) == []
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("latpanel: warning: cannot write the operator cache")
    assert "No space left on device" in err[0]


def test_an_unusable_folder_only_warns(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    r = Resampler(LAYOUT, W, H, cache=OperatorCache(blocker / "operators"))
    assert r(image()).shape == (LAYOUT.cells_total, 3)
    assert capsys.readouterr().err.startswith("latpanel: warning: cannot write the operator cache")


WRITER = """
import sys
from latpanel.layout import load_layout
from latpanel.resample import Resampler
from latpanel.resample.cache import OperatorCache
layout = load_layout(sys.argv[1])
c = OperatorCache(sys.argv[2])
op = Resampler(layout, int(sys.argv[3]), int(sys.argv[4]))._op
k = c.key(layout, int(sys.argv[3]), int(sys.argv[4]), "contain", 0, None, "area")
for _ in range(int(sys.argv[5])):
    c.store(k, op)
"""


def test_two_processes_writing_at_once_leave_a_whole_file(tmp_path):
    w, h = 320, 240  # a file of some size, so writes take a while
    c = OperatorCache(tmp_path)
    k = key(c, w, h)
    reference = Resampler(LAYOUT, w, h)._op
    procs = [subprocess.Popen([sys.executable, "-c", WRITER, str(HEX256), str(tmp_path), str(w), str(h), "25"])
             for _ in range(2)]
    seen, deadline = 0, time.monotonic() + 60
    while any(p.poll() is None for p in procs) and time.monotonic() < deadline:
        op = c.load(k, LAYOUT.cells_total)  # at any moment: no file yet, or a whole one
        if op is not None:
            seen += 1
            assert all(np.array_equal(v, op.arrays()[n]) for n, v in reference.arrays().items())
    for p in procs:
        assert p.wait(timeout=60) == 0
    assert c.load(k, LAYOUT.cells_total) is not None
    assert [p.name for p in tmp_path.iterdir()] == [c.path(k).name]  # no temporary file left
    assert seen > 0


def test_trim_drops_the_least_recently_used(tmp_path):
    c = OperatorCache(tmp_path)
    keys = [key(c, w=W + i) for i in range(4)]
    for i, k in enumerate(keys[:3]):
        c.store(k, Resampler(LAYOUT, W + i, H)._op)
    size = c.path(keys[0]).stat().st_size
    now = time.time()
    for i, k in enumerate(keys[:3]):
        os.utime(c.path(k), (now - 300 + 100 * i, now - 300 + 100 * i))  # 0 oldest, 2 newest
    assert c.load(keys[0], LAYOUT.cells_total) is not None  # a use: 0 is now the newest
    c.max_bytes = int(2.5 * size)  # room for two and a half
    c.store(keys[3], Resampler(LAYOUT, W + 3, H)._op)
    left = {p.name for p in tmp_path.iterdir()}
    assert left == {c.path(keys[0]).name, c.path(keys[3]).name}
    # the file just written stays even when it alone is over the limit
    c.max_bytes = 1
    c.trim(keep=c.path(keys[3]))
    assert {p.name for p in tmp_path.iterdir()} == {c.path(keys[3]).name}


def test_temporary_files_of_dead_writers_are_removed(tmp_path):
    c = OperatorCache(tmp_path)
    old, fresh = tmp_path / ".x.1.2.tmp", tmp_path / ".y.3.4.tmp"
    old.write_bytes(b"half")
    fresh.write_bytes(b"being written")
    os.utime(old, (time.time() - 2 * npz_cache.STALE_TEMP_S,) * 2)
    c.trim()
    assert not old.exists() and fresh.exists()


def test_the_folder_is_the_users_cache_or_latpanel_cache_dir(tmp_path, monkeypatch):
    from platformdirs import user_cache_dir

    monkeypatch.delenv("LATPANEL_CACHE_DIR", raising=False)
    assert cache_mod.default_cache().folder == Path(user_cache_dir("latpanel", appauthor=False)) / "operators"
    monkeypatch.setenv("LATPANEL_CACHE_DIR", str(tmp_path / "mine"))
    assert cache_mod.default_cache().folder == tmp_path / "mine" / "operators"


def test_latpanel_stream_stores_the_operator_and_reads_it_the_next_time(tmp_path):
    picture = tmp_path / "p.png"
    img = image(7, 96, 64)
    img[0, 0] = (10, 200, 30)
    cv2.imwrite(str(picture), img[..., ::-1].copy())  # RGB -> the BGR OpenCV writes
    env = dict(os.environ, LATPANEL_CACHE_DIR=str(tmp_path / "cache"))

    def stream(dump):
        subprocess.run([sys.executable, "-m", "latpanel", "stream", str(picture), "--port", f"sim://{HEX256}",
                        "--layout", str(HEX256), "--frames", "1", "--keep", "--dump", str(dump)],
                       env=env, check=True, capture_output=True, timeout=120)
        return np.load(dump)[-1]

    first = stream(tmp_path / "1.npy")
    files = list((tmp_path / "cache" / "operators").iterdir())
    assert [f.name.split("-")[1] for f in files] == ["96x64"]
    assert np.array_equal(first, Resampler(LAYOUT, 96, 64)(img))
    # replace it with an operator no geometry gives; the next run must show it
    c = OperatorCache(tmp_path / "cache" / "operators")
    c.store(c.key(LAYOUT, 96, 64, "contain", 0, None, "area"), crafted(LAYOUT.cells_total, 96, 64))
    second = stream(tmp_path / "2.npy")
    assert (second == (10, 200, 30)).all()
