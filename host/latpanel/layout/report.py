"""What `latpanel layout check` says about a valid layout, for people and for scripts."""
from __future__ import annotations

from .model import Layout
from .points import shift_fractions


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
    width = max(len(k) for k, _ in rows)
    return f"{layout.source}: ok\n" + "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)
