"""What `latpanel layout check` says about a valid layout, for people and for scripts."""
from __future__ import annotations

from .model import Layout
from .points import shift_fractions


MIN_HEX_RATIO = 0.9  # every searched power of two from 2 to 65536 cells reaches 0.93 or more
MIN_BRIGHTNESS = 0.1  # a budget that lets full white reach less than this is almost surely a mistake
MIN_PITCH_MM = 1.0  # the smallest RGB LED packages are 1 x 1 mm (1010): closer LEDs cannot be built


def _overlapping_neighbour(layout: Layout):
    """(dx, dy) in mm between two LEDs whose packages (led.package_mm, unrotated, centred on their
    points) would overlap, or None. Two such boxes overlap iff |dx| < pw and |dy| < ph, so only
    lattice vectors shorter than the package's diagonal can: those are enumerated, shortest first."""
    from .geometry import _short_vectors

    lat, n = layout.lattice, layout.cells
    w, h = layout.size_mm
    pw, ph = layout.led.package_mm
    unit = w / lat.aspect.w / n  # mm per weighted lattice unit: dx = x * w_aspect * unit
    bound = int((pw * pw + ph * ph) / (unit * unit)) + 1
    for x, y in _short_vectors(lat.basis, lat.aspect, bound):
        dx, dy = abs(x) * w / n, abs(y) * h / n
        if dx < pw and dy < ph:
            return dx, dy
    return None


def warnings(layout: Layout) -> list[str]:
    """What is valid but probably not what the designer meant, one line each."""
    out = []
    white, budget = layout.full_white_ma, layout.budget_ma
    if white > 0 and budget / white < MIN_BRIGHTNESS:
        out.append(f"power.budget_ma: {budget} mA lets full white ({white} mA) reach only "
                   f"{100 * budget / white:.1f} % brightness; the firmware's power limiter will keep the panel dim")
    if layout.led is not None:
        hit = _overlapping_neighbour(layout)
        if hit is not None:
            pw, ph = layout.led.package_mm
            out.append(f"led.package_mm: neighbouring LEDs are {hit[0]:.3f} x {hit[1]:.3f} mm apart, so "
                       f"{pw:g} x {ph:g} mm packages would overlap")
    elif layout.min_dist_mm < MIN_PITCH_MM:
        out.append(f"module.size_mm: LEDs {layout.min_dist_mm:.3g} mm apart are closer than the smallest RGB "
                   f"LED packages ({MIN_PITCH_MM:g} mm)")
    ratio = layout.lattice.hex_ratio
    if ratio < MIN_HEX_RATIO:
        out.append(f"module.lattice.g: the minimum distance is {ratio:.3f} of a hexagonal lattice's (below "
                   f"{MIN_HEX_RATIO}): cells are far from hexagonal; `latpanel lattice search` finds a better g")
    return out


def summary(layout: Layout) -> dict:
    lat = layout.lattice
    return {
        "ok": True,
        "file": layout.source,
        "layout_id": layout.layout_id,
        "name": layout.name,
        "cells": layout.cells_total,
        "modules": layout.module_count,
        "cells_per_module": layout.cells,
        "grid": list(layout.grid),
        "addressing": layout.addressing,
        "scan_lines": layout.scan_lines,
        "columns": layout.columns,
        "lattice": {"n": lat.n, "g": list(lat.g), "shift": list(layout.document["module"]["lattice"]["shift"]),
                    "family": layout.family},
        "module_mm": list(layout.size_mm),
        "panel_mm": list(layout.panel_mm),
        "min_dist_mm": layout.min_dist_mm,
        "hex_ratio": lat.hex_ratio,
        "full_white_ma": layout.full_white_ma,
        "budget_ma": layout.budget_ma,
        "warnings": warnings(layout),
    }


def text(layout: Layout) -> str:
    lat = layout.lattice
    s1, s2 = shift_fractions(layout.document["module"]["lattice"]["shift"])
    w, h = layout.size_mm
    pw, ph = layout.panel_mm
    mods = layout.module_count
    addressing = "chain" if layout.addressing == "chain" else f"select, {layout.select_bits} bits"
    order = layout.document["modules"]["order"]
    order = order if isinstance(order, str) else "explicit"
    demux = layout.demux_rule or "table"
    white, budget = layout.full_white_ma, layout.budget_ma
    power = f"{white} mA of {budget} mA budget ({100 * white / budget:.0f} %)"
    if white > budget:
        power += f"; the firmware limits brightness to {100 * budget / white:.0f} %"
    rows = [
        ("name", layout.name),
        ("layout id", layout.layout_id),
        ("cells", f"{layout.cells_total} = {mods} module{'s' if mods > 1 else ''} x {layout.cells}"),
        ("modules", f"{layout.grid[0]} x {layout.grid[1]} grid of {w:g} x {h:g} mm ({pw:g} x {ph:g} mm), "
                    f"{addressing}, order {order}"),
        ("lattice", f"L({lat.n}, ({lat.g[0]}, {lat.g[1]})) {layout.family}, shift ({s1}, {s2})"),
        ("min distance", f"{layout.min_dist_mm:.3f} mm, hex ratio {lat.hex_ratio:.4f}"),
        ("scan", f"{layout.scan_lines} lines x {layout.columns} columns, "
                 f"{layout.drive['address_bits']} address bits, {layout.drive['chain']['length']} chain bits, "
                 f"map {demux}"),
        ("full white", power),
    ]
    rows += [("warning", w) for w in warnings(layout)]
    width = max(len(k) for k, _ in rows)
    return f"{layout.source}: ok\n" + "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)
