#!/usr/bin/env python3
"""Independent reference for the display's bit-plane conversion (stdlib only).

Reads a layout JSON file itself (never the latpanel package nor the exported C header), expands the
demux rule and the module order itself from the format's definition (README "Hardware layouts",
host/latpanel/layout/demux.py's docstring), and writes a C header with a deterministic test frame,
the expected shift stream of one refresh (address and every bit plane of every row, in scan order)
for a linear LUT (level = v * 257) at full brightness, the expected OE on-times, and the map of every
cell channel to (row, chain index).

The wiring rules it implements, which lp_display_map.h documents for the firmware:
- chain addressing: rows = scan lines; a row's chain is modules x chain bits, module k (chain order)
  at chain indices k * chain_bits ...; select addressing: rows = modules x scan lines, row address
  (module << address_bits) | line, one module's chain per row;
- within a module: cell column pos, channel slot s (color_order, shift order) at pos * channels + s;
- chain index 0 is nearest the data input; plane bit j (shifted j-th, LSB first in byte order)
  lands at chain index row_bits - 1 - j;
- plane b of a row holds bit b of code = level >> (16 - depth); planes are shown b = 0, 1, ...

Usage: display_reference.py LAYOUT.json OUT.h [--depth D]
"""
from __future__ import annotations

import argparse
import json
import math
from fractions import Fraction

CANONICAL = "RGBWA"


def exact_points(n, g, shift):
    """Integer numerators (X_i, Y_i) over a common denominator of cell i's position in the unit
    square: ((i g1 mod n) / n + s1, (i g2 mod n) / n + s2) mod 1, exact (shifts are dyadic floats)."""
    s1, s2 = Fraction(shift[0]), Fraction(shift[1])
    d = math.lcm(s1.denominator, s2.denominator)
    den = n * d
    o1, o2 = int(s1 * den), int(s2 * den)
    return [(((i * g[0]) % n * d + o1) % den, ((i * g[1]) % n * d + o2) % den) for i in range(n)]


def demux_table(layout):
    """table[i] = (scan_line, chain_pos) of lattice index i."""
    n = layout["module"]["cells"]
    columns = layout["drive"]["chain"]["columns"]
    dm = layout["demux_map"]
    if "table" in dm:
        return [tuple(e) for e in dm["table"]]
    lat = layout["module"]["lattice"]
    pts = exact_points(n, lat["g"], lat["shift"])
    rule = dm["rule"]
    if rule == "rows":  # y descending (line 0 at the top), then x ascending, then index
        order = sorted(range(n), key=lambda i: (-pts[i][1], pts[i][0], i))
    elif rule == "columns":  # x ascending, then y descending, then index
        order = sorted(range(n), key=lambda i: (pts[i][0], -pts[i][1], i))
    elif rule == "index":
        order = list(range(n))
    else:
        raise SystemExit(f"unknown demux rule {rule!r}")
    table = [None] * n
    for k, i in enumerate(order):
        table[i] = (k // columns, k % columns)
    return table


def module_count(layout):
    cols, rows = layout["modules"]["grid"]
    order = layout["modules"]["order"]
    return len(order) if isinstance(order, list) else cols * rows


def frame(cells, channels):
    """A deterministic frame with every bit pattern likely: a 31-bit LCG's upper bits."""
    x, out = 12345, []
    for _ in range(cells * channels):
        x = (x * 1103515245 + 12345) & 0x7FFFFFFF
        out.append((x >> 16) & 0xFF)
    return out


def reference(layout, depth):
    n = layout["module"]["cells"]
    drive = layout["drive"]
    lines, abits = drive["scan_lines"], drive["address_bits"]
    chain = drive["chain"]
    columns, channels, chain_bits = chain["columns"], chain["channels_per_cell"], chain["length"]
    letters = chain["color_order"]
    present = [c for c in CANONICAL if c in letters]
    slot_channel = [present.index(c) for c in letters]  # slot s -> canonical channel
    modules = module_count(layout)
    select = layout["modules"]["addressing"] == "select"
    table = demux_table(layout)

    rows = modules * lines if select else lines
    row_bits = chain_bits if select else modules * chain_bits
    # where (cell, channel) goes
    where = {}
    for k in range(modules):
        for i in range(n):
            line, pos = table[i]
            for s in range(channels):
                local = pos * channels + s
                if select:
                    row, idx = (k << abits) | line, local
                else:
                    row, idx = line, k * chain_bits + local
                where[(k * n + i, slot_channel[s])] = (row, idx)
    assert len(where) == rows * row_bits

    cells = modules * n
    rgb = frame(cells, channels)
    # the codes at each (row, chain index)
    codes = [[0] * row_bits for _ in range(rows)]
    for (cell, c), (row, idx) in where.items():
        level = rgb[cell * channels + c] * 257
        codes[row][idx] = level >> (16 - depth)
    row_bytes = (row_bits + 7) // 8
    planes = []
    for row in range(rows):
        per_row = []
        for b in range(depth):
            data = bytearray(row_bytes)
            for j in range(row_bits):
                if codes[row][row_bits - 1 - j] >> b & 1:
                    data[j // 8] |= 1 << (j % 8)
            per_row.append(bytes(data))
        planes.append(per_row)
    row_of = [where[(cell, c)][0] for cell in range(cells) for c in range(channels)]
    chain_of = [where[(cell, c)][1] for cell in range(cells) for c in range(channels)]
    return dict(rows=rows, row_bits=row_bits, row_bytes=row_bytes, cells=cells, rgb=rgb, planes=planes,
                row_of=row_of, chain_of=chain_of, addresses=list(range(rows)),
                on_ns=[drive["lsb_ns"] << b for b in range(depth)])


def c_array(values, per_line=16, indent="    "):
    values = list(values)
    return ",\n".join(indent + ", ".join(str(v) for v in values[k:k + per_line])
                      for k in range(0, len(values), per_line))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("layout")
    ap.add_argument("header")
    ap.add_argument("--depth", type=int)
    args = ap.parse_args()
    with open(args.layout, encoding="utf-8") as f:
        layout = json.load(f)
    depth = args.depth or layout["drive"]["bit_depth"]
    r = reference(layout, depth)
    planes = ",\n".join(
        "    {\n" + ",\n".join("        {" + ", ".join(str(v) for v in p) + "}" for p in row) + "\n    }"
        for row in r["planes"])
    out = f"""/* generated by display_reference.py from {layout["name"]}; do not edit */
#ifndef LP_DISPLAY_REF_H
#define LP_DISPLAY_REF_H

#include <stdint.h>

#define LP_REF_LAYOUT_NAME "{layout["name"]}"
#define LP_REF_ROWS {r["rows"]}u
#define LP_REF_ROW_BITS {r["row_bits"]}u
#define LP_REF_ROW_BYTES {r["row_bytes"]}u
#define LP_REF_DEPTH {depth}u
#define LP_REF_CELLS {r["cells"]}u
#define LP_REF_BLANK_NS {layout["drive"]["blank_ns"]}u

/* the test frame, RGB888 in logical order; shown through the linear LUT level = v * 257 */
static const uint8_t lp_ref_frame[{len(r["rgb"])}] = {{
{c_array(r["rgb"])}
}};
/* per row in scan order: its address, then its planes b = 0 ... depth - 1 as shifted */
static const uint32_t lp_ref_address[{r["rows"]}] = {{
{c_array(r["addresses"])}
}};
static const uint8_t lp_ref_planes[{r["rows"]}][{depth}][{r["row_bytes"]}] = {{
{planes}
}};
/* OE on-time of plane b at full brightness */
static const uint32_t lp_ref_on_ns[{depth}] = {{ {", ".join(map(str, r["on_ns"]))} }};
/* row and chain index of cell * 3 + channel (canonical R, G, B) */
static const uint32_t lp_ref_row_of[{len(r["row_of"])}] = {{
{c_array(r["row_of"])}
}};
static const uint32_t lp_ref_chain_of[{len(r["chain_of"])}] = {{
{c_array(r["chain_of"])}
}};

#endif /* LP_DISPLAY_REF_H */
"""
    with open(args.header, "w", encoding="utf-8") as f:
        f.write(out)


if __name__ == "__main__":
    main()
