"""A validated layout as the rest of the program uses it: lattice, module grid, drive, demux map."""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

from ..lattice import Aspect, Rank1Lattice
from .checks import explicit_table
from .colours import slot_channels
from .demux import inverse
from .layout_id import canonical_form, layout_id
from .order import expand_order
from .points import shift_fractions


@dataclass(frozen=True)
class Led:
    """The LED part placed at every cell (the layout's optional `led`), for pick-and-place files."""

    part: str  # manufacturer part number: the placement file's value column
    footprint: str  # KiCad footprint, LIBRARY:NAME or NAME
    package_mm: tuple[float, float]  # body size along x and y, placed unrotated on the cell's point

    @property
    def footprint_name(self) -> str:
        """The footprint without its library, as KiCad's position file writes it (Package column)."""
        return self.footprint.rpartition(":")[2]


@dataclass(frozen=True)
class Layout:
    document: dict  # the validated JSON document, as read
    source: str  # the file it came from (for messages and the generated-file banner)

    @property
    def name(self) -> str:
        return self.document["name"]

    # --- module and lattice
    @property
    def cells(self) -> int:
        """Cells per module (n)."""
        return self.document["module"]["cells"]

    @property
    def size_mm(self) -> tuple[float, float]:
        w, h = self.document["module"]["size_mm"]
        return float(w), float(h)

    @property
    def family(self) -> str:
        return self.document["module"]["lattice"]["family"]

    @cached_property
    def lattice(self) -> Rank1Lattice:
        lat = self.document["module"]["lattice"]
        aspect = Aspect.of(*self.document["module"]["size_mm"])
        return Rank1Lattice(self.cells, tuple(lat["g"]), shift_fractions(lat["shift"]), aspect)

    @property
    def min_dist_mm(self) -> float:
        # Rank1Lattice.min_dist is in units of the module height; the panel tiles modules
        # seamlessly, so this is also the minimum distance across module borders.
        return self.lattice.min_dist * self.size_mm[1]

    @cached_property
    def led(self) -> Led | None:
        led = self.document.get("led")
        if led is None:
            return None
        w, h = led["package_mm"]
        return Led(led["part"], led["footprint"], (float(w), float(h)))

    # --- modules
    @property
    def grid(self) -> tuple[int, int]:
        c, r = self.document["modules"]["grid"]
        return c, r

    @property
    def module_count(self) -> int:
        return self.grid[0] * self.grid[1]

    @property
    def cells_total(self) -> int:
        return self.module_count * self.cells

    @property
    def addressing(self) -> str:
        return self.document["modules"]["addressing"]

    @property
    def select_bits(self) -> int:
        return self.document["modules"].get("select_bits", 0)

    @cached_property
    def order(self) -> list[tuple[int, int]]:
        """Grid position [col, row] of each module, in chain/select order."""
        return expand_order(self.document["modules"]["order"], self.document["modules"]["grid"])

    @property
    def panel_mm(self) -> tuple[float, float]:
        return self.grid[0] * self.size_mm[0], self.grid[1] * self.size_mm[1]

    # --- drive
    @property
    def drive(self) -> dict:
        return self.document["drive"]

    @property
    def scan_lines(self) -> int:
        return self.drive["scan_lines"]

    @property
    def columns(self) -> int:
        return self.drive["chain"]["columns"]

    @property
    def channels(self) -> int:
        return self.drive["chain"]["channels_per_cell"]

    @property
    def color_order(self) -> str:
        return self.drive["chain"]["color_order"]

    @property
    def slot_channels(self) -> list[int]:
        return slot_channels(self.color_order)

    @property
    def demux_rule(self) -> str | None:
        return self.document["demux_map"].get("rule")

    @cached_property
    def demux(self) -> list[tuple[int, int]]:
        """(scan_line, chain_pos) of each cell of a module, by lattice index."""
        return explicit_table(self.document)

    @cached_property
    def demux_cell(self) -> list[list[int]]:
        """Lattice index of the cell at [scan_line][chain_pos]."""
        return inverse(self.demux, self.scan_lines, self.columns)

    # --- power
    @property
    def ma_per_channel(self) -> list[int]:
        return self.document["power"]["ma_per_channel"]

    @property
    def budget_ma(self) -> int:
        return self.document["power"]["budget_ma"]

    @property
    def full_white_ma(self) -> int:
        """Peak current with every cell white at full drive: one scan line of each lit module at once.

        Chained modules all show the same scan line; selected modules are lit one at a time.
        """
        lit_modules = self.module_count if self.addressing == "chain" else 1
        return lit_modules * self.columns * sum(self.ma_per_channel)

    # --- identity
    @cached_property
    def canonical(self) -> str:
        return canonical_form(self.document, self.demux, self.order)

    @cached_property
    def layout_id(self) -> str:
        return layout_id(self.canonical)
