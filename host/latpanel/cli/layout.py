"""`latpanel layout ...`: check, new, show, export hardware layout files."""
from __future__ import annotations

import argparse
import json
import re
import sys

from ..errors import UserError
from .arg_types import layout_file
from ..outputs import PICTURE, formats_text

EXPORT_FORMATS = {"c": ".h", "csv": ".csv", "kicad-pos": ".pos", "jlcpcb-cpl": ".csv", "svg": ".svg",
                  "xlights": ".xmodel", "ledmap": ".json"}  # -o's extension


def configure(layout) -> None:
    """The `latpanel layout` parser's options and handler."""
    layout.description = "Hardware layout files: one strict JSON document per panel."
    commands = layout.add_subparsers(dest="command", metavar="COMMAND", parser_class=type(layout))
    commands.required = True

    shipped = commands.add_parser("list", help="the layouts latpanel ships, usable by name",
                                  description="The layouts installed with latpanel: name, cells, modules, size and "
                                              "file. Every command that takes a layout file also takes one of these "
                                              "names (a file of that name in the current folder comes first).")
    shipped.add_argument("--json", action="store_true", help="print a JSON list")
    shipped.set_defaults(handler=_list)

    check = commands.add_parser("check", help="validate a layout and summarize it",
                                description="Validate a layout file (schema, then semantic checks) and print a summary. "
                                            "Every problem is reported, one line each; exit 2 if there are any.")
    check.add_argument("file", metavar="FILE", type=layout_file,
                       help="a layout file, or the name of a shipped layout (latpanel layout list)")
    check.add_argument("--json", action="store_true", help="print the summary or the errors as JSON on stdout")
    check.add_argument("--board", choices=("stm32f4", "host"),
                       help="also state the flash and RAM the firmware for this layout needs on the board; exit 2 "
                            "if it does not fit (stm32f4: 48 KB application flash, 128 KB RAM; over the 64 KB RAM "
                            "goal is a warning; host: no limit)")
    check.set_defaults(handler=_check)

    new = commands.add_parser("new", help="search a lattice and write a new layout file",
                              description="Search the maximized-minimum-distance lattice for the module and write "
                                          "a layout file that passes check.")
    new.add_argument("name", metavar="NAME", help="layout name (letters, digits, _ . -)")
    new.add_argument("--cells", type=int, required=True, metavar="N", help="cells per module, a power of two")
    new.add_argument("--modules", type=_pair(int), required=True, metavar="CxR", help="module grid, e.g. 2x2")
    new.add_argument("--module-size", type=_pair(float), required=True, metavar="WxH", help="module size in mm, e.g. 160x160")
    new.add_argument("--family", choices=("korobov", "coprime", "general"), default="korobov",
                     help="lattice search family (default korobov)")
    new.add_argument("--scan-lines", type=int, metavar="S",
                     help="scan lines per module (default 2^floor(log2(N)/2), at most 32)")
    new.add_argument("--addressing", choices=("chain", "select"), default="chain", help="module addressing (default chain)")
    new.add_argument("--order", choices=("rows", "serpentine"), default="rows", help="module chain order (default rows)")
    new.add_argument("--map", choices=("rows", "columns", "index"), default="rows", help="demux rule (default rows)")
    new.add_argument("--channels", type=int, default=3, help="channels per cell (default 3)")
    new.add_argument("--color-order", metavar="ORDER", help="channel colours in shift order (default RGB, RGBW, ...)")
    new.add_argument("--bit-depth", type=int, default=8, help="default modulation bits (default 8)")
    new.add_argument("--ma-per-channel", type=_ma_list, default=[20], metavar="MA[,MA...]",
                     help="LED current per channel in mA, one value for all or one per channel (default 20)")
    new.add_argument("--budget-ma", type=int, metavar="B", help="supply budget in mA (default: full white, rounded up)")
    new.add_argument("-o", "--output", metavar="FILE", help="output file (default NAME.json)")
    new.add_argument("--force", action="store_true", help="overwrite an existing file")
    new.set_defaults(handler=_new)

    show = commands.add_parser("show", help="draw the panel as a picture at physical scale",
                               description="Draw the panel at scale pixels per mm, up is up: cells coloured by scan "
                                           "line, LEDs, cell indices (left out when the cells are too small for "
                                           "them to be read), module borders, each module's place in the chain "
                                           "order and arrows along it; below the panel a legend with the "
                                           "scan-line colour key.")
    show.add_argument("file", metavar="FILE", type=layout_file,
                      help="a layout file, or the name of a shipped layout")
    show.add_argument("-o", "--output", required=True, metavar="OUT.png", help=f"the picture: {formats_text(PICTURE)}")
    show.add_argument("--scale", type=float, default=4.0, metavar="PX_PER_MM", help="pixels per mm (default 4)")
    show.add_argument("--no-indices", action="store_true", help="leave out the cell indices")
    # the picture is the panel plus a margin and the legend: layout.draw.picture_size(layout, scale) is its size
    show.set_defaults(handler=_show)

    export = commands.add_parser(
        "export", help="write a C header, pick-and-place files, a diffuser SVG or a matrix map",
        description="c: C11 header for the firmware. "
                    "kicad-pos: KiCad footprint position file (.pos: Ref Val Package PosX PosY Rot Side) and "
                    "jlcpcb-cpl: JLCPCB placement list (CSV: Designator, Mid X, Mid Y, Layer, Rotation), both for "
                    "ONE module (the modules are identical boards): designators D1..Dn by lattice index, mm in the "
                    "module's frame (origin at its bottom-left corner, y up), value and footprint from the "
                    "layout's \"led\", which they need; a warning when a package would overhang the module edge. "
                    "csv: every LED of the whole panel (LED1.., panel mm, origin bottom-left), for checking. "
                    "svg: a laser-cut diffuser grid in mm: --style walls (default) is one piece, a hole per cell "
                    "with walls and an outer frame; --style outlines cuts every cell free. "
                    "xlights: an xLights custom model (.xmodel) and ledmap: a WLED 2D ledmap (ledmap.json), "
                    "the cells on the coarsest rectangular grid that gives each its own position (row 0 at "
                    "the top), node k = logical cell k - 1, for mapping the cells by position in those tools.")
    export.add_argument("file", metavar="FILE", type=layout_file,
                        help="a layout file, or the name of a shipped layout")
    export.add_argument("--format", required=True, choices=EXPORT_FORMATS)
    export.add_argument("-o", "--output", required=True, metavar="OUT",
                        help="the file to write, named by its format: "
                             + ", ".join(f"{ext} ({fmt})" for fmt, ext in EXPORT_FORMATS.items()))
    export.add_argument("--style", choices=("walls", "outlines"),
                        help="svg: walls (default): one piece, the cells are holes; outlines: each shared edge "
                             "cut once, the cells come out loose")
    export.add_argument("--wall", type=float, metavar="MM",
                        help="svg walls: wall thickness between neighbouring cells (default 1)")
    export.add_argument("--frame", type=float, metavar="MM",
                        help="svg walls: material between the outer edge and the edge cells (default: the wall)")
    export.add_argument("--kerf", type=float, metavar="MM",
                        help="svg walls: the width the laser cuts away; paths are offset by half of it so the "
                             "walls and frame come out as given (default 0: cut on the nominal outlines)")
    export.set_defaults(handler=_export)


def _pair(kind):
    def parse(text: str):
        m = re.fullmatch(r"\s*([0-9.]+)\s*[xX]\s*([0-9.]+)\s*", text)
        try:
            a, b = kind(m.group(1)), kind(m.group(2))
        except (AttributeError, ValueError):
            raise argparse.ArgumentTypeError(f"expected AxB, e.g. 2x2 or 160x160, not {text!r}") from None
        if a <= 0 or b <= 0:
            raise argparse.ArgumentTypeError(f"both sides must be positive, not {text!r}")
        return a, b

    parse.__name__ = f"{kind.__name__} pair"
    return parse


def _ma_list(text: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected mA as integers, e.g. 20 or 20,18,22, not {text!r}") from None


def _report_invalid(exc) -> int:
    for line in exc.lines:
        print(f"latpanel: error: {line}", file=sys.stderr)
    return exc.exit_status


def _list(args) -> int:
    from ..layout.load import load_layout
    from ..layout.shipped import shipped

    rows = []
    for name, path in shipped().items():
        layout = load_layout(str(path))
        rows.append({"name": name, "cells": layout.cells_total, "modules": f"{layout.grid[0]}x{layout.grid[1]}",
                     "size_mm": [round(v, 3) for v in layout.panel_mm], "file": str(path)})
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'NAME':<12} {'CELLS':>6}  {'MODULES':<8} {'SIZE (mm)':<16} FILE")
    for r in rows:
        print(f"{r['name']:<12} {r['cells']:>6}  {r['modules']:<8} {r['size_mm'][0]:g} x {r['size_mm'][1]:g}".ljust(46)
              + f" {r['file']}")
    return 0


def _check(args) -> int:
    from ..layout import LayoutInvalid, load_layout
    from ..layout.report import summary, text

    try:
        layout = load_layout(args.file)
    except LayoutInvalid as exc:
        if args.json:
            print(json.dumps({"ok": False, "file": args.file, "errors": exc.lines}, indent=2))
            return exc.exit_status
        return _report_invalid(exc)
    fit = None
    if args.board is not None:
        from ..layout.board_budget import budget

        fit = budget(layout, args.board)
        if fit.over():
            line = f"{args.file}: does not fit {args.board}: it needs " + "; ".join(fit.over())
            if args.json:
                print(json.dumps({"ok": False, "file": args.file, "errors": [line]}, indent=2))
            else:
                print(f"latpanel: error: {line}", file=sys.stderr)
            return 2
        for warning in fit.warnings():
            print(f"latpanel: warning: {warning}", file=sys.stderr)
    if args.json:
        print(json.dumps({**summary(layout), **({"board": fit.as_json()} if fit else {})}, indent=2))
    else:
        print(text(layout) + (f"\n{fit.line()}" if fit else ""))
    return 0


def _write(path: str, text: str) -> None:
    from ..outputs import write_text

    write_text(path, text)


def _new(args) -> int:
    from ..layout import LayoutInvalid, validate
    from ..layout.checks import is_power_of_two
    from ..layout.colours import default_color_order
    from ..layout.jsonfmt import dumps
    from ..layout.new import new_document
    from ..layout.schema import limit
    from ..outputs import check_output, write_text
    from ..progress import Progress

    # the schema's limits first: a search for a layout the schema refuses would be wasted work
    most_cells, most_modules = limit("module", "cells"), limit("modules", "grid")
    if not is_power_of_two(args.cells) or not 2 <= args.cells <= most_cells:
        raise UserError(f"--cells {args.cells}: expected a power of two from 2 to {most_cells}")
    if max(args.modules) > most_modules:
        raise UserError(f"--modules {args.modules[0]}x{args.modules[1]}: at most {most_modules} modules a side")
    if args.scan_lines is not None and not (is_power_of_two(args.scan_lines) and args.scan_lines <= args.cells):
        raise UserError(f"--scan-lines: {args.scan_lines} is not a power of two up to {args.cells}")
    count = args.modules[0] * args.modules[1]
    if args.addressing == "select" and not is_power_of_two(count):
        raise UserError(f"--addressing select: {count} modules is not a power of two")
    if len(args.ma_per_channel) not in (1, args.channels):
        raise UserError(f"--ma-per-channel: {len(args.ma_per_channel)} values for {args.channels} channels")
    if args.color_order is None and default_color_order(args.channels) is None:
        raise UserError(f"--color-order: no default for {args.channels} channels; name them, e.g. --color-order RG")
    path = args.output or f"{args.name}.json"
    check_output(path, "-o", (".json",), exclusive=not args.force)
    with Progress("searching") as progress:
        doc = new_document(
            args.name, args.cells, args.modules, args.module_size, family=args.family, scan_lines=args.scan_lines,
            addressing=args.addressing, order=args.order, demux_rule=args.map, channels=args.channels,
            color_order=args.color_order, bit_depth=args.bit_depth, ma_per_channel=args.ma_per_channel,
            budget_ma=args.budget_ma, progress=progress)
    try:
        layout = validate(doc, path)
    except LayoutInvalid as exc:
        raise UserError("these options give an invalid layout: " + "; ".join(exc.problems)) from None
    write_text(path, dumps(doc) + "\n", exclusive=not args.force)
    from ..layout.report import warnings

    for line in warnings(layout):
        print(f"latpanel: warning: {path}: {line}", file=sys.stderr)
    print(f"{path}: layout id {layout.layout_id}")
    return 0


def _show(args) -> int:
    from ..layout import LayoutInvalid, load_layout
    from ..layout.draw import picture_size, write_png
    from ..outputs import PICTURE, check_output, check_picture_size

    check_output(args.output, "-o", PICTURE)
    if not args.scale > 0:
        raise UserError(f"--scale: {args.scale} must be positive")
    try:
        layout = load_layout(args.file)
    except LayoutInvalid as exc:
        return _report_invalid(exc)
    pw, ph = layout.panel_mm
    if min(pw, ph) * args.scale < 1:
        raise UserError(f"--scale {args.scale:g}: the panel would be {pw * args.scale:.2g} x {ph * args.scale:.2g} px, "
                        f"smaller than 1 px; raise --scale")
    width, height = picture_size(layout, args.scale, not args.no_indices)
    check_picture_size(width, height, f"--scale {args.scale:g}")
    write_png(layout, args.output, args.scale, indices=not args.no_indices)
    print(f"{args.output}: {width} x {height} px ({args.scale:g} px/mm)")
    return 0


def _export(args) -> int:
    from ..layout import LayoutInvalid, load_layout
    from ..outputs import check_output

    walls = _export_walls(args)
    check_output(args.output, "-o", (EXPORT_FORMATS[args.format],))
    try:
        layout = load_layout(args.file)
    except LayoutInvalid as exc:
        return _report_invalid(exc)
    if args.format == "c":
        from ..layout.export_c import header

        text = header(layout)
    elif args.format == "csv":
        from ..layout.export_csv import pick_and_place

        text = pick_and_place(layout)
    elif args.format in ("kicad-pos", "jlcpcb-cpl"):
        from ..layout.export_pnp import jlcpcb_cpl, kicad_pos, overhang_warning

        text = kicad_pos(layout) if args.format == "kicad-pos" else jlcpcb_cpl(layout)
        warning = overhang_warning(layout)
        if warning:
            print(f"latpanel: warning: {args.file}: {warning}", file=sys.stderr)
    elif args.format in ("xlights", "ledmap"):
        from ..layout.export_matrix import wled_ledmap, xlights_model

        text = xlights_model(layout) if args.format == "xlights" else wled_ledmap(layout)
    else:
        from ..layout.export_svg import svg

        text = svg(layout, args.style or "walls", walls)
    _write(args.output, text)
    print(f"{args.output}: {args.format} export of {layout.name} ({layout.layout_id})")
    return 0


def _export_walls(args):
    """The svg walls options, checked (UserError) before any work; None unless they apply."""
    given = [f"--{k}" for k in ("style", "wall", "frame", "kerf") if getattr(args, k) is not None]
    if args.format != "svg":
        if given:
            raise UserError(f"{given[0]}: only for --format svg")
        return None
    if args.style == "outlines":
        if len(given) > 1:
            raise UserError(f"{given[-1]}: only for --style walls (outlines have no walls)")
        return None
    from ..layout.export_svg import DEFAULT_WALL_MM, Walls

    wall = DEFAULT_WALL_MM if args.wall is None else args.wall
    for name, value in (("--wall", wall), ("--frame", args.frame)):
        if value is not None and not value > 0:
            raise UserError(f"{name} {value:g}: must be more than 0 mm")
    kerf = 0.0 if args.kerf is None else args.kerf
    if not kerf >= 0:
        raise UserError(f"--kerf {kerf:g}: must be 0 mm or more")
    return Walls(wall, kerf, args.frame)
