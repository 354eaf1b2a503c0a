"""What a layout costs a board: the flash and RAM of the firmware built for it, and whether they fit.

Only part of the firmware grows with the layout, all of it static storage sized from lp_layout.h:

  RAM (.bss), firmware/src/core:
    lp_display.c   3 plane buffers (shown, ready, being converted), each a 40-byte header and
                   LP_DISPLAY_PLANE_BYTES = rows x LP_DISPLAY_MAX_DEPTH (12) x row bytes
                   (lp_display_map.h); the latest frame (cells x 3), the dithering residuals
                   (cells x 3 x u16) and one row's codes (row bits x u16)
    lp_frames.h    LP_FRAME_BUFFERS (2) receive buffers of cells x 3 bytes and a 12-byte tail
    lp_device.c    the test pattern's frame, cells x 3
  flash (.rodata), lp_layout.h from export_c.py, the tables the application links:
    lp_demux_cell  (lp_display.c's conversion) and lp_demux_line (lp_patterns.c's scan-line
                   pattern), one entry per cell of a module in the type export_c picks, and
                   lp_color_order (one byte per channel); lp_demux_pos and lp_module_grid are
                   used only by the simulator and the tests, so the linker drops them.

Everything else (code, the colour tables, the link's buffers) does not depend on the layout: it
is a constant measured with arm-none-eabi-size (FIXED_* below). tests/test_board_budget.py checks
the estimate against the linker's figures for five layouts; a firmware change that moves the
constants fails it there.

The board's limits come from its linker script: the application region (APP, 48 KB, which is
also the project's flash goal) and RAM (the RAM and NOINIT regions, 128 KB: SRAM1 + SRAM2).
Over either, the link fails, so the check refuses. The RAM goal (64 KB, README's size goals)
is a warning only: a layout over it links and runs on the chip.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import RuntimeFailure, UserError
from ..resources import data_path
from .export_c import c_type
from .model import Layout

STM32F4_MEMORY_LD = data_path("firmware", "ports", "stm32f4", "stm32f4_memory.ld")

BOARDS = ("stm32f4", "host")
RAM_GOAL = 64 * 1024  # README, "Size goals"; the flash goal is the linker's APP region itself

# lp_display.c, lp_frames.h: the buffer counts and fixed parts of the scaled structures.
PLANE_BUFFERS = 3
PLANE_HEADER_B = 40         # plane_buffer's fields before planes[] (2 x u8 + 6 x u32 + u64 + u16, aligned)
MAX_DEPTH = 12              # LP_DISPLAY_MAX_DEPTH
FRAME_BUFFERS = 2           # LP_FRAME_BUFFERS
FRAME_BUF_TAIL_B = 12       # lp_frame_buf's fields after rgb[] (2 x u8 + u16 + 2 x u32)

# Measured with arm-none-eabi-size -A (firmware 0.1.0, gcc-arm-none-eabi 12.2): the application's
# size minus the layout's part computed below, for hex256, quad1024, rect512 and generated 2048-cell
# chain and select layouts, linked in firmware/components.json's order. RAM: .data + .bss, 13732 ...
# 13740 B (the scan interrupt's code runs from SRAM, LP_PORT_SCAN_CODE, and varies by a few bytes with
# the layout; alignment padding between objects depends on the link order), taken as 13740 B, plus
# the 4 B gap before .bss (8-byte aligned): the RAM figure is an upper bound within 16 B; the stack
# and the NOINIT region come from the linker script. Flash: .text + .ARM.exidx + .data, about
# 27929 ... 28133 B with protocol 1.1 (the code changes a little with the layout: module loops,
# select addressing, 16-bit tables), taken as 28136 B; the drain of USB's replies before a reset and
# the record sector's address from the linker (flash.c) add 132 B, so 28268 B: the flash figure is
# an upper bound. Of these, the USB device (firmware/src/usb with CDC and HID, ports/stm32f4/usb_otg_fs.c and links.c) takes
# about 10.8 KB of flash and 4.35 KB of RAM (its transmit ring alone 2 KB, its receive slots 1.1 KB).
FIXED_FLASH_B = 28268
FIXED_RAM_B = 13740 + 4

@dataclass(frozen=True)
class Budget:
    """A layout's needs on a board, in bytes, and the board's limits (None: no limit)."""
    board: str
    flash: int | None
    ram: int | None
    flash_limit: int | None
    ram_limit: int | None
    ram_goal: int | None
    parts: dict = field(default_factory=dict)  # what the layout adds, by buffer (bytes)
    drive: tuple = ()  # what the board's port cannot drive, one phrase each

    def over(self) -> list[str]:
        """The limits the layout exceeds, one phrase each ("138.8 KB RAM, 11072 B more than ...")."""
        found = list(self.drive)
        if self.flash_limit is not None and self.flash > self.flash_limit:
            found.append(f"{kb(self.flash)} flash, {self.flash - self.flash_limit} B more than the board's "
                         f"{kb(self.flash_limit)} application region")
        if self.ram_limit is not None and self.ram > self.ram_limit:
            found.append(f"{kb(self.ram)} RAM, {self.ram - self.ram_limit} B more than the board's "
                         f"{kb(self.ram_limit)}")
        return found

    def warnings(self) -> list[str]:
        if self.ram_goal is None or self.over() or self.ram <= self.ram_goal:
            return []
        return [f"{self.board}: {kb(self.ram)} RAM is over the project's {kb(self.ram_goal)} goal "
                f"(it fits the chip's {kb(self.ram_limit)})"]

    def line(self) -> str:
        if self.flash_limit is None and self.ram_limit is None:
            return f"{self.board}: no flash or RAM limit (the simulator's device runs in the host's memory)"
        return (f"{self.board}: needs {kb(self.flash)} flash / {kb(self.ram)} RAM "
                f"of the board's {kb(self.flash_limit)} / {kb(self.ram_limit)}")

    def as_json(self) -> dict:
        return {"board": self.board, "flash": self.flash, "ram": self.ram, "flash_limit": self.flash_limit,
                "ram_limit": self.ram_limit, "ram_goal": self.ram_goal, "fits": not self.over(),
                "drive": list(self.drive),
                "warnings": self.warnings(), "parts": dict(self.parts)}


def kb(n: int) -> str:
    text = f"{n / 1024:.1f}"
    return f"{text[:-2] if text.endswith('.0') else text} KB"


def _align4(n: int) -> int:
    return (n + 3) & ~3


def _align8(n: int) -> int:
    return (n + 7) & ~7


def layout_parts(layout: Layout) -> dict:
    """The layout-sized storage of the application, by name (bytes), as the C sources size it."""
    cells, per_module = layout.cells_total, layout.cells
    chain_bits = layout.drive["chain"]["length"]
    if layout.addressing == "select":  # lp_display_map.h
        rows, row_bits = layout.module_count * layout.scan_lines, chain_bits
    else:
        rows, row_bits = layout.scan_lines, layout.module_count * chain_bits
    row_bytes = (row_bits + 7) // 8
    frame_bytes = cells * 3  # RGB888 whatever the LEDs (lp_frames.h)
    size = {"uint8_t": 1, "uint16_t": 2, "uint32_t": 4, "uint64_t": 8}
    return {
        "ram_plane_buffers": PLANE_BUFFERS * _align8(PLANE_HEADER_B + rows * MAX_DEPTH * row_bytes),  # a u64 in it
        "ram_display_frame": frame_bytes + 2 * frame_bytes + 2 * row_bits,
        "ram_receive_buffers": FRAME_BUFFERS * (_align4(frame_bytes + 4) + FRAME_BUF_TAIL_B - 4),
        "ram_pattern_frame": frame_bytes,
        "ram_dma_padded_row": _align4(row_bytes),  # drive.c: a row with its pad zeros, for the DMA
        "flash_demux_tables": per_module * (size[c_type(per_module - 1)] + size[c_type(layout.scan_lines - 1)]),
        "flash_color_order": layout.channels,
    }


_REGION = re.compile(r"^\s*(\w+)\s*\([a-z]+\)\s*:\s*ORIGIN\s*=\s*[^,]+,\s*LENGTH\s*=\s*([^\n]+?)\s*$", re.M)
_STACK = re.compile(r"^\s*STACK_SIZE\s*=\s*([^;]+);", re.M)


def _ld_value(expr: str) -> int:
    """A linker script size such as 48K, 128K - 16 or 0x4000 (sums and differences only)."""
    total = 0
    for sign, number, unit in re.findall(r"([+-]?)\s*(0[xX][0-9a-fA-F]+|\d+)\s*([KM]?)", expr):
        value = int(number, 0) * {"": 1, "K": 1024, "M": 1024 * 1024}[unit]
        total += -value if sign == "-" else value
    return total


def stm32f4_memory(path: Path = STM32F4_MEMORY_LD) -> dict:
    """The region lengths (APP, RAM, NOINIT, ...) and STACK_SIZE from the board's memory map."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise RuntimeFailure(f"cannot read {path} (--board needs the source tree): {exc.strerror}") from None
    regions = {name: _ld_value(length) for name, length in _REGION.findall(text)}
    stack = _STACK.search(text)
    if not {"APP", "RAM", "NOINIT"} <= regions.keys() or stack is None:
        raise RuntimeFailure(f"{path}: no APP, RAM and NOINIT regions or STACK_SIZE in it")
    return {**regions, "STACK_SIZE": _ld_value(stack.group(1))}


# firmware/ports/stm32f4/drive.c: one chain (SPI1), address lines then module select bits on
# PC0..PC7 (ADDRESS_MASK 0xFF), and the colour pipeline's three channels per cell. A row's chain
# goes out as one DMA2 transfer of bytes, whose count register is 16 bits (RM0090 10.5.6, DMA_SxNDTR).
STM32F4_ADDRESS_LINES = 8
STM32F4_CHANNELS = 3
STM32F4_DMA_MAX_BYTES = 65535


def stm32f4_drive_problems(layout: Layout) -> tuple:
    """What the STM32F4 port's pins cannot drive, naming the port's limit."""
    found = []
    if layout.channels != STM32F4_CHANNELS:
        found.append(f"{layout.channels} channels per cell, but the STM32F4 port drives {STM32F4_CHANNELS} "
                     "(R, G, B)")
    address_bits = max(0, (layout.scan_lines - 1).bit_length())
    lines = address_bits + (layout.select_bits if layout.addressing == "select" else 0)
    if lines > STM32F4_ADDRESS_LINES:
        found.append(f"{lines} address and select lines ({address_bits} + {lines - address_bits}), but the "
                     f"STM32F4 port has {STM32F4_ADDRESS_LINES} (PC0..PC7)")
    row_bits = layout.drive["chain"]["length"] * (1 if layout.addressing == "select" else layout.module_count)
    if (row_bits + 7) // 8 > STM32F4_DMA_MAX_BYTES:
        found.append(f"a row's chain of {row_bits} bits ({(row_bits + 7) // 8} B), but the STM32F4 port shifts a "
                     f"row in one DMA2 transfer of at most {STM32F4_DMA_MAX_BYTES} B (DMA_SxNDTR)")
    return tuple(found)


def budget(layout: Layout, board: str) -> Budget:
    if board not in BOARDS:
        raise UserError(f"--board: unknown board {board!r} (one of: {', '.join(BOARDS)})")
    parts = layout_parts(layout)
    if board == "host":
        return Budget(board, None, None, None, None, None, parts)
    mem = stm32f4_memory()
    flash = FIXED_FLASH_B + sum(v for k, v in parts.items() if k.startswith("flash_"))
    # What the RAM region holds: .data and .bss, the stack after them (ALIGN(8) in stm32f4.ld);
    # plus the NOINIT region whole, as nothing else can use it.
    data_bss = FIXED_RAM_B + sum(v for k, v in parts.items() if k.startswith("ram_"))
    ram = (data_bss + 7) // 8 * 8 + mem["STACK_SIZE"] + mem["NOINIT"]
    return Budget(board, flash, ram, mem["APP"], mem["RAM"] + mem["NOINIT"], RAM_GOAL, parts,
                  stm32f4_drive_problems(layout))
