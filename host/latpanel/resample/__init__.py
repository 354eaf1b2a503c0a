"""Pictures onto lattice panels: exact area resampling of images and rasterization of primitives.

Resampler(layout, w, h, ...) builds, once (or reads from an OperatorCache on disk, cache.py), the
sparse operator that holds the exact area of every cell's Voronoi polygon over every source pixel,
and applies it to each frame; rasterize(layout, shapes)
lights the cells of lines, triangles and circles by rasterizing in the lattice basis.
"""
from .raster import draw_fig15, fig15_cells, rasterize
from .resampler import Resampler

__all__ = ["Resampler", "rasterize", "draw_fig15", "fig15_cells"]
