"""What a simulator run leaves behind: snapshots, a video, a record of every perceived frame.

Pictures show the panel at physical scale (`scale` px per mm), each Voronoi cell of the layout
(latpanel.layout.geometry.cells) filled with its perceived colour (SimPanel.perceived_uint8(): the
colours as sent, within LUT rounding), optionally with cell outlines and module borders, optionally
beside the last source frame (the frame the host sent, drawn the same way) or a source picture.

    PanelPainter(layout, scale).paint(cells) -> BGR image (numpy)
    Recorder      every perceived frame: frame_ids, cells (frames x cells x 3 uint8) -> .npz
    Snapshots     a PNG every N refreshes (numbered) and/or one at the end
    Video         the run as mp4 (mp4v), avi (MJPG) or an animated png/webp, at fps of virtual time
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..canvas import Canvas
from ..layout.geometry import cells as cell_polygons
from ..layout.geometry import to_mm

DEFAULT_SCALE = 2.0  # px per mm
BACKGROUND = (0, 0, 0)  # a dark panel between cells (there is none: the cells tile the panel)
OUTLINE = (70, 70, 70)
BORDER = (140, 140, 140)
GAP_PX = 12


class PanelPainter:
    """Fills the layout's cells with colours; the polygons are computed once."""

    def __init__(self, layout, scale: float = DEFAULT_SCALE, outlines: bool = False, modules: bool = True) -> None:
        self.layout = layout
        self.scale = scale
        self.outlines = outlines
        self.modules = modules
        w, h = layout.panel_mm
        self._canvas = Canvas(0.0, 0.0, w, h, scale, background=BACKGROUND)
        self.polys = [self._canvas.px([to_mm(layout, p) for p in poly]) for poly in cell_polygons(layout)]
        mw, mh = layout.size_mm
        self.module_rects = [self._canvas.px([(c * mw, r * mh), ((c + 1) * mw, r * mh), ((c + 1) * mw, (r + 1) * mh),
                                              (c * mw, (r + 1) * mh)]) for c, r in layout.order]

    @property
    def size(self) -> tuple[int, int]:
        return self._canvas.width, self._canvas.height

    def paint(self, colours) -> np.ndarray:
        """A BGR image of the panel showing (cells, 3) uint8 RGB colours in logical order."""
        import cv2

        colours = np.asarray(colours)
        if colours.shape != (len(self.polys), 3):
            raise ValueError(f"expected ({len(self.polys)}, 3) colours, not {colours.shape}")
        colours = np.clip(colours, 0, 255).astype(np.uint8)
        image = np.zeros((self._canvas.height, self._canvas.width, 3), np.uint8)
        sub = Canvas.SUB
        for poly, (r, g, b) in zip(self.polys, colours.tolist()):
            # no anti-aliasing: neighbouring cells meet without a seam of background
            cv2.fillPoly(image, [poly], (b, g, r), cv2.LINE_8, sub)
        if self.outlines:
            cv2.polylines(image, self.polys, True, OUTLINE[::-1], 1, cv2.LINE_AA, sub)
        if self.modules:
            cv2.polylines(image, self.module_rects, True, BORDER[::-1], max(1, round(0.5 * self.scale)),
                          cv2.LINE_AA, sub)
        return image


def fit_picture(image_bgr: np.ndarray, width: int, height: int) -> np.ndarray:
    """The picture scaled to cover width x height and centre-cropped (how demo.py samples it)."""
    import cv2

    h, w = image_bgr.shape[:2]
    k = max(width / w, height / h)
    scaled = cv2.resize(image_bgr, (max(width, round(w * k)), max(height, round(h * k))), interpolation=cv2.INTER_AREA)
    y0 = (scaled.shape[0] - height) // 2
    x0 = (scaled.shape[1] - width) // 2
    return scaled[y0:y0 + height, x0:x0 + width]


def beside(*images: np.ndarray, gap: int = GAP_PX, labels=None) -> np.ndarray:
    """Images side by side on a dark grey strip, top-aligned, optional label under each."""
    import cv2

    label_h = 22 if labels else 0
    h = max(im.shape[0] for im in images) + label_h
    w = sum(im.shape[1] for im in images) + gap * (len(images) + 1)
    out = np.full((h + 2 * gap, w, 3), 40, np.uint8)
    x = gap
    for k, im in enumerate(images):
        out[gap:gap + im.shape[0], x:x + im.shape[1]] = im
        if labels:
            cv2.putText(out, labels[k], (x, gap + h - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (230, 230, 230), 1,
                        cv2.LINE_AA)
        x += im.shape[1] + gap
    return out


def write_png(path, image: np.ndarray) -> None:
    """The picture as PNG or JPEG by its name (latpanel.outputs: whole or not at all)."""
    from ..outputs import write_picture

    write_picture(path, image)


class Recorder:
    """Every perceived frame: one row per refresh whose picture or frame id differs from the row
    before (an unchanged picture on the next refresh is the same perceived frame), with the index
    of its first refresh and its virtual time."""

    def __init__(self) -> None:
        self.frame_ids: list[int] = []
        self.cells: list[np.ndarray] = []
        self.refresh: list[int] = []
        self.t_ns: list[int] = []

    def __call__(self, runner, index: int, frame_id) -> None:
        self.add(runner.panel, index, frame_id)

    def add(self, panel, index: int, frame_id) -> None:
        cells = np.array(panel.perceived_uint8(), np.uint8, copy=True)
        fid = -1 if frame_id is None else int(frame_id)
        if self.cells and self.frame_ids[-1] == fid and np.array_equal(self.cells[-1], cells):
            return
        self.frame_ids.append(fid)
        self.cells.append(cells)
        self.refresh.append(int(index))
        self.t_ns.append(int(panel.now_ns))

    def arrays(self) -> dict:
        n = len(self.cells)
        cells = np.stack(self.cells) if n else np.zeros((0, 0, 3), np.uint8)
        return {"frame_ids": np.array(self.frame_ids, np.int64), "cells": cells,
                "refresh": np.array(self.refresh, np.int64), "t_ns": np.array(self.t_ns, np.int64)}

    def save(self, path) -> None:
        import io

        from ..outputs import write_bytes

        buf = io.BytesIO()  # np.savez_compressed would append .npz to other names
        np.savez_compressed(buf, **self.arrays())
        write_bytes(path, buf.getvalue())


class Pictures:
    """Pictures of the panel: the perceived colours, optionally beside the last source frame."""

    def __init__(self, layout, scale: float = DEFAULT_SCALE, outlines: bool = False, modules: bool = True,
                 with_source: bool = False) -> None:
        self.painter = PanelPainter(layout, scale, outlines, modules)
        self.with_source = with_source

    def image(self, runner) -> np.ndarray:
        with runner.panel_lock:
            perceived = np.array(runner.panel.perceived_uint8(), np.uint8, copy=True)
        return self.compose(perceived, runner.sent.last if runner.sent is not None else None)

    def compose(self, perceived, source=None) -> np.ndarray:
        panel = self.painter.paint(perceived)
        if not self.with_source:
            return panel
        if source is None:
            src = np.zeros_like(panel)
            label = "source: no frame yet"
        else:
            src = self.painter.paint(source[1])
            label = f"source frame {source[0]}"
        return beside(src, panel, labels=[label, "perceived"])


class Snapshots:
    """A numbered PNG every `every` refreshes: STEM-000001.png, … next to FILE."""

    def __init__(self, pictures: Pictures, path, every: int) -> None:
        self.pictures, self.every = pictures, every
        p = Path(path)
        self.pattern = str(p.with_name(p.stem + "-{:06d}" + (p.suffix or ".png")))
        self.written: list[str] = []

    def __call__(self, runner, index: int, frame_id) -> None:
        if index % self.every == 0:
            name = self.pattern.format(index)
            write_png(name, self.pictures.compose(runner.panel.perceived_uint8(),
                                                  runner.sent.last if runner.sent is not None else None))
            self.written.append(name)


class Video:
    """The run at `fps` frames per second of virtual time (a refresh shows until the next one)."""

    def __init__(self, pictures: Pictures, path, fps: float = 30.0) -> None:
        self.pictures, self.path, self.fps = pictures, str(path), fps
        self.frame_ns = 1e9 / fps
        self.next_ns: float | None = None
        self.frames = 0
        self._writer = None
        self._animation: list[np.ndarray] | None = None
        self._last = None

    def __call__(self, runner, index: int, frame_id) -> None:
        now = runner.panel.now_ns
        if self.next_ns is None:
            self.next_ns = now
        if now < self.next_ns:
            return
        image = self.pictures.compose(runner.panel.perceived_uint8(),
                                      runner.sent.last if runner.sent is not None else None)
        while self.next_ns <= now:
            self._add(image)
            self.next_ns += self.frame_ns

    def _add(self, image: np.ndarray) -> None:
        import cv2

        from ..errors import RuntimeFailure

        suffix = Path(self.path).suffix.lower()
        if suffix in (".png", ".webp", ".apng", ".avif"):
            if self._animation is None:
                self._animation = []
            self._animation.append(image)
        else:
            if self._writer is None:
                Path(self.path).parent.mkdir(parents=True, exist_ok=True)
                fourcc = cv2.VideoWriter_fourcc(*("MJPG" if suffix == ".avi" else "mp4v"))
                h, w = image.shape[:2]
                self._writer = cv2.VideoWriter(self.path, fourcc, self.fps, (w, h))
                if not self._writer.isOpened():
                    raise RuntimeFailure(f"could not open {self.path} for video")
            self._writer.write(image)
        self.frames += 1
        self._last = image

    def close(self, runner=None) -> None:
        """Finish the file (with the final picture when nothing was captured yet)."""
        import cv2

        from ..errors import RuntimeFailure

        if self.frames == 0 and runner is not None:
            self._add(self.pictures.image(runner))
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        if self._animation:
            Path(self.path).parent.mkdir(parents=True, exist_ok=True)
            anim = cv2.Animation()
            anim.frames = self._animation
            anim.durations = [max(1, round(1000 / self.fps))] * len(self._animation)
            if not cv2.imwriteanimation(self.path, anim):
                raise RuntimeFailure(f"could not write {self.path}")
            self._animation = None
