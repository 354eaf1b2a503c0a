"""Pictures, video and record of a simulator run; the demo's sampling and streaming."""
from pathlib import Path

import numpy as np
import pytest

from latpanel.layout.geometry import centres, to_mm
from latpanel.layout.load import load_layout
from latpanel.sim import output
from test_sim_fake import FakePanel

ROOT = Path(__file__).resolve().parent.parent
HEX256 = ROOT / "hw_layouts" / "hex256.json"


@pytest.fixture(scope="module")
def layout():
    return load_layout(str(HEX256))


def test_cells_are_filled_with_their_colours_at_physical_scale(layout):
    painter = output.PanelPainter(layout, scale=3.0, modules=False)
    w, h = layout.panel_mm
    assert painter.size == (round(w * 3), round(h * 3))
    rng = np.random.default_rng(0)
    colours = rng.integers(0, 256, (layout.cells_total, 3), dtype=np.uint8)
    image = painter.paint(colours)
    for k, p in enumerate(centres(layout)):
        x, y = to_mm(layout, p)
        u, v = int(x * 3), int((h - y) * 3)
        assert tuple(image[v, u, ::-1]) == tuple(colours[k])
    with pytest.raises(ValueError):
        painter.paint(colours[:10])


def test_beside_source_and_outlines(layout):
    pictures = output.Pictures(layout, 1.0, outlines=True, with_source=True)
    cells = np.full((256, 3), 128, np.uint8)
    im = pictures.compose(cells, (3, cells))
    one = pictures.painter.size
    assert im.shape[1] == 2 * one[0] + 3 * output.GAP_PX


def test_record_has_frame_ids_and_cells(tmp_path, layout):
    panel = FakePanel(HEX256)
    rec = output.Recorder()
    panel.on_refresh(lambda i, fid: rec.add(panel, i, fid))
    panel.advance(20_000_000)
    rec.save(tmp_path / "r.npz")
    data = np.load(tmp_path / "r.npz")
    assert data["frame_ids"].tolist() == [-1]  # unchanged refreshes are the same perceived frame
    assert data["cells"].shape == (1, 256, 3) and data["cells"].dtype == np.uint8
    assert data["refresh"].tolist() == [1]


@pytest.mark.parametrize("name", ["v.mp4", "v.avi", "v.png"])
def test_video_files(tmp_path, layout, name):
    panel = FakePanel(HEX256)

    class R:  # the part of a runner the writers use
        sent = None

    R.panel = panel
    video = output.Video(output.Pictures(layout, 1.0), tmp_path / name, fps=100)
    panel.on_refresh(lambda i, fid: video(R, i, fid))
    panel.advance(50_000_000)
    video.close()
    assert video.frames == 5 or video.frames == 6
    assert (tmp_path / name).stat().st_size > 0


def test_demo_streams_a_picture_and_writes_it_beside_the_source(tmp_path, monkeypatch):
    from latpanel.sim import demo

    out = tmp_path / "demo.png"
    monkeypatch.chdir(ROOT)
    assert demo.main(["--layout", "hw_layouts/hex256.json", "--image", "demo/astronaut.png", "-o", str(out)]) == 0
    import cv2

    im = cv2.imread(str(out))
    assert im is not None and im.shape[1] > 2 * im.shape[0] * 0.8


def test_demo_resamples_each_cell_by_area(layout):
    image = np.zeros((100, 100, 3), np.uint8)
    image[:50, :, 2] = 255  # top half red (BGR)
    from latpanel.sim.demo import resample_cells

    cells = resample_cells(layout, image)
    ys = np.array([to_mm(layout, p)[1] for p in centres(layout)])
    h = layout.panel_mm[1]
    top = ys > h / 2 + 10
    bottom = ys < h / 2 - 10
    assert (cells[top, 0] == 255).all() and (cells[bottom, 0] == 0).all()
    middle = ~top & ~bottom
    assert (cells[middle, 0] > 0).any() and (cells[middle, 0] < 255).any()  # cells across the edge mix


def test_square_grid_has_the_cell_count_in_pixels():
    from latpanel.sim.demo import square_grid

    image = np.random.default_rng(1).integers(0, 256, (90, 160, 3), dtype=np.uint8)
    grid = square_grid(image, 1024, 320, 320)
    assert grid.shape == (320, 320, 3)
    blocks = grid[::10, ::10]  # 32 x 32 pixels of 10 x 10
    assert np.array_equal(np.repeat(np.repeat(blocks, 10, 0), 10, 1), grid)
