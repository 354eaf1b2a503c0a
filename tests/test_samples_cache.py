"""The on-disk cache of the cells' sample points (paper/samples_cache.py): what it reads back is what
was built, a second pattern build reads instead of building, keys keep layouts and k apart, broken
or foreign files are rebuilt (never a crash), an unwritable folder only warns, and `latpanel stream
pattern:zoneplate` fills the user's cache folder."""
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from latpanel.cli import main
from latpanel.layout.load import load_layout
from latpanel.paper import cell_sampling, samples_cache
from latpanel.paper.cell_sampling import CellSamples
from latpanel.paper.samples_cache import SamplesCache, cell_samples

ROOT = Path(__file__).resolve().parent.parent
HEX256 = load_layout(str(ROOT / "hw_layouts" / "hex256.json"))
RECT512 = load_layout(str(ROOT / "hw_layouts" / "rect512.json"))
K = 5


def same(a: CellSamples, b: CellSamples) -> None:
    for name, v in a.arrays().items():
        w = b.arrays()[name]
        assert v.dtype == w.dtype and np.array_equal(v, w), name


def no_build(monkeypatch):
    def refuse(self, layout, k):
        raise AssertionError("built although cached")

    monkeypatch.setattr(CellSamples, "_build", refuse)


def test_stored_samples_read_back_as_built_and_are_not_built_again(tmp_path, monkeypatch):
    c = SamplesCache(tmp_path)
    assert c.load(HEX256, K) is None
    built = cell_samples(HEX256, K, c)
    assert c.path(c.key(HEX256, K)).is_file()
    no_build(monkeypatch)
    loaded = cell_samples(HEX256, K, c)
    same(built, loaded)
    scene = cell_sampling.zone_plate_on_panel(HEX256)
    assert np.array_equal(built.native_means(scene), loaded.native_means(scene))
    assert np.array_equal(loaded.samples()[1], built.samples()[1])


def test_a_second_pattern_build_reads_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LATPANEL_CACHE_DIR", str(tmp_path))
    first = cell_sampling.scene_cells(cell_sampling.checkerboard_on_panel, HEX256, K)
    assert len(list((tmp_path / "cell_samples").glob("*.npz"))) == 1
    no_build(monkeypatch)
    assert np.array_equal(cell_sampling.scene_cells(cell_sampling.checkerboard_on_panel, HEX256, K), first)
    with pytest.raises(AssertionError, match="built although cached"):  # another k is not there
        cell_sampling.scene_cells(cell_sampling.checkerboard_on_panel, HEX256, K + 1)


def test_keys_keep_layouts_k_and_code_apart(tmp_path, monkeypatch):
    c = SamplesCache(tmp_path)
    keys = {c.key(HEX256, K), c.key(HEX256, K + 1), c.key(RECT512, K)}
    assert len(keys) == 3 and len({c.path(k) for k in keys}) == 3
    # the same layout moved by a millimetre is another geometry under the same name
    doc = json.loads(Path(HEX256.source).read_text())
    doc["module"]["size_mm"] = [doc["module"]["size_mm"][0] + 1, doc["module"]["size_mm"][1]]
    edited = tmp_path / "hex256.json"
    edited.write_text(json.dumps(doc))
    other = load_layout(str(edited))
    assert c.key(other, K) != c.key(HEX256, K)
    # an edit of the code that makes the samples is another key too
    before = c.key(HEX256, K)
    monkeypatch.setattr(samples_cache, "_code_digest", "0" * 64)
    assert c.key(HEX256, K) != before


def test_broken_and_foreign_files_are_rebuilt(tmp_path):
    c = SamplesCache(tmp_path)
    good = cell_samples(HEX256, K, c)
    path = c.path(c.key(HEX256, K))
    whole = path.read_bytes()
    # truncated, garbage, empty
    for data in (whole[: len(whole) // 2], b"not a zip", b""):
        path.write_bytes(data)
        assert c.load(HEX256, K) is None
        same(cell_samples(HEX256, K, c), good)  # rebuilt and stored again
        assert c.load(HEX256, K) is not None
    # a file under the right name and key whose arrays do not fit the layout
    arrays = good.arrays()
    for name, bad in (("centres", arrays["centres"][:-1]), ("foreign_cells", arrays["foreign_cells"] + 10 ** 6),
                      ("edge_mask", arrays["edge_mask"].astype(np.int64)), ("offsets", arrays["offsets"][:0])):
        c.store_arrays(c.key(HEX256, K), {**arrays, name: bad})
        assert c.load(HEX256, K) is None, name
    # one array too many or too few
    c.store_arrays(c.key(HEX256, K), {**arrays, "extra": np.zeros(1)})
    assert c.load(HEX256, K) is None
    c.store_arrays(c.key(HEX256, K), {k: v for k, v in arrays.items() if k != "shares"})
    assert c.load(HEX256, K) is None
    with zipfile.ZipFile(path) as z:
        assert "key.npy" in z.namelist()


def test_an_unusable_folder_only_warns_once(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    c = SamplesCache(blocker / "cell_samples")
    for _ in range(2):
        s = cell_samples(HEX256, K, c)
        assert s.k == K
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("latpanel: warning: cannot write the cell samples cache")
    assert err[0].endswith("cell samples are rebuilt each run")


def test_stream_pattern_zoneplate_fills_the_users_cache(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("LATPANEL_CACHE_DIR", str(tmp_path))
    for _ in range(2):
        rc = main(["stream", "pattern:zoneplate", "--port", "sim://hex256", "--layout", "hex256",
                   "--frames", "1", "--keep", "--json"])
        out = capsys.readouterr()
        assert rc == 0, out.err
        assert json.loads(out.out)["frames_submitted"] == 1
    files = list((tmp_path / "cell_samples").glob("*.npz"))
    assert len(files) == 1 and files[0].name.startswith(f"{HEX256.layout_id}-k{cell_sampling.default_k(HEX256)}")
