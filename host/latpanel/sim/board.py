"""The virtual board's description, computed from a layout file by the Python layout model.

This is what the simulator's board (simulator/virtual_board.h) knows about the electronics: how
many scan rows and bits per row, which row answers to each demultiplexer address, and for each
row's chain index the logical cell and colour channel it lights (or none). It is derived here
from the layout JSON (latpanel.layout), never from the firmware's generated tables, so a board
described by another layout than the firmware was built for shows what that hardware would show.

Wiring (the convention of firmware/src/core/lp_display_map.h and README "Hardware layouts"):
- chain addressing: all modules share one shift chain in `modules.order` and show the same scan
  line; rows = scan lines, address = line, a row has module_count * chain.length bits, module k
  owning chain indices k * length ... (k + 1) * length - 1 (module 0 nearest the data input);
- select addressing: rows = modules x scan lines, address = (module << address_bits) | line, a
  row has one module's chain.length bits;
- within a module's chain, chain position pos and channel slot s (colour order, shift order) sit
  at pos * channels_per_cell + s; the cell at (line, pos) is the demux map's inverse, and the
  logical cell index is module * cells + lattice index.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..layout import Layout, load_layout

# The firmware takes RGB888 frames: the perceived picture has these channels (canonical order).
CHANNELS = 3


@dataclass(frozen=True)
class BoardDescription:
    rows: int
    row_bits: int
    cells: int
    channels: int
    row_address: np.ndarray     # (rows,) demux address of each row
    row_of_address: np.ndarray  # (addresses,) int32: row, or -1
    row_module: np.ndarray      # (rows,) module (place in order) lit by the row, -1: all (chain)
    row_line: np.ndarray        # (rows,) scan line of the row
    cell: np.ndarray            # (rows, row_bits) int32 logical cell, or -1
    channel: np.ndarray         # (rows, row_bits) int32 channel 0 R, 1 G, 2 B, or -1

    @property
    def target(self) -> np.ndarray:
        """(rows * row_bits,) int32: cell * channels + channel, or -1 (what vb_init takes)."""
        t = np.where(self.cell >= 0, self.cell * self.channels + self.channel, -1)
        return np.ascontiguousarray(t.reshape(-1), dtype=np.int32)


def describe(layout: Layout) -> BoardDescription:
    n, lines, columns = layout.cells, layout.scan_lines, layout.columns
    per_cell, length = layout.channels, layout.drive["chain"]["length"]
    modules, abits = layout.module_count, layout.drive["address_bits"]
    demux_cell = np.array(layout.demux_cell, dtype=np.int64)  # [line][pos] -> lattice index
    slots = layout.slot_channels  # slot -> canonical colour index (R, G, B, W, A)
    slot_channel = np.array([c if c < CHANNELS else -1 for c in slots], dtype=np.int64)

    local = np.arange(length)
    pos, slot = local // per_cell, local % per_cell
    valid = pos < columns
    pos_c = np.minimum(pos, columns - 1)

    def module_bits(k: int, line: int):
        cell = np.where(valid, k * n + demux_cell[line][pos_c], -1)
        ch = np.where(valid, slot_channel[slot], -1)
        cell = np.where(ch >= 0, cell, -1)
        return cell, np.where(cell >= 0, ch, -1)

    if layout.addressing == "select":
        rows, row_bits = modules * lines, length
        row_module = np.repeat(np.arange(modules), lines)
        row_line = np.tile(np.arange(lines), modules)
        row_address = (row_module << abits) | row_line
        parts = [module_bits(int(k), int(line)) for k, line in zip(row_module, row_line)]
    else:
        rows, row_bits = lines, modules * length
        row_module = np.full(rows, -1)
        row_line = np.arange(lines)
        row_address = row_line.copy()
        parts = []
        for line in range(lines):
            bits = [module_bits(k, line) for k in range(modules)]
            parts.append((np.concatenate([b[0] for b in bits]), np.concatenate([b[1] for b in bits])))
    cell = np.stack([p[0] for p in parts]).astype(np.int32)
    channel = np.stack([p[1] for p in parts]).astype(np.int32)
    row_of_address = np.full(int(row_address.max()) + 1, -1, dtype=np.int32)
    row_of_address[row_address] = np.arange(rows, dtype=np.int32)
    return BoardDescription(rows, row_bits, layout.cells_total, CHANNELS, row_address.astype(np.int64),
                            row_of_address, row_module.astype(np.int64), row_line.astype(np.int64), cell, channel)


def board_from_layout(path: str) -> BoardDescription:
    """The board description of a layout file (LayoutInvalid when the file is not a valid layout)."""
    return describe(load_layout(str(path)))
