"""`latpanel layout ...`: check, new, show, export hardware layout files."""
from __future__ import annotations

import argparse
import json
import re
import sys

from .errors import RuntimeFailure, UserError

EXPORT_FORMATS = ("c", "csv", "svg")
MAX_IMAGE_PX = 16384


def register(groups) -> None:
    layout = groups.add_parser("layout", help="hardware layout files: check, new, show, export",
                               description="Hardware layout files: one strict JSON document per panel.")
    commands = layout.add_subparsers(dest="command", metavar="COMMAND", parser_class=type(layout))
    commands.required = True

    check = commands.add_parser("check", help="validate a layout and summarize it",
                                description="Validate a layout file (schema, then semantic checks) and print a summary. "
                                            "Every problem is reported, one line each; exit 2 if there are any.")
    check.add_argument("file", metavar="FILE")
    check.add_argument("--json", action="store_true", help="print the summary or the errors as JSON on stdout")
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

    show = commands.add_parser("show", help="draw the panel as a PNG at physical scale",
                               description="Draw the panel's cells (coloured by scan line), LEDs, cell indices and "
                                           "module borders as a PNG, scale pixels per mm, up is up.")
    show.add_argument("file", metavar="FILE")
    show.add_argument("-o", "--output", required=True, metavar="OUT.png")
    show.add_argument("--scale", type=float, default=4.0, metavar="PX_PER_MM", help="pixels per mm (default 4)")
    show.add_argument("--no-indices", action="store_true", help="leave out the cell indices")
    show.set_defaults(handler=_show)

    export = commands.add_parser("export", help="write a C header, pick-and-place CSV or diffuser SVG",
                                 description="c: C11 header for the firmware; csv: pick-and-place (mm, origin "
                                             "bottom-left); svg: cell outlines for a laser-cut diffuser grid.")
    export.add_argument("file", metavar="FILE")
    export.add_argument("--format", required=True, choices=EXPORT_FORMATS)
    export.add_argument("-o", "--output", required=True, metavar="OUT")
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


def _check(args) -> int:
    from .layout import LayoutInvalid, load_layout
    from .layout.report import summary, text

    try:
        layout = load_layout(args.file)
    except LayoutInvalid as exc:
        if args.json:
            print(json.dumps({"ok": False, "file": args.file, "errors": exc.lines}, indent=2))
            return exc.exit_status
        return _report_invalid(exc)
    print(json.dumps(summary(layout), indent=2) if args.json else text(layout))
    return 0


def _write(path: str, text: str, exclusive: bool = False) -> None:
    try:
        with open(path, "x" if exclusive else "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
    except FileExistsError:
        raise UserError(f"{path} exists; use --force to overwrite it") from None
    except OSError as exc:
        raise RuntimeFailure(f"cannot write {path}: {exc.strerror}") from None


def _new(args) -> int:
    from .layout import LayoutInvalid, validate
    from .layout.checks import is_power_of_two
    from .layout.colours import default_color_order
    from .layout.jsonfmt import dumps
    from .layout.new import new_document
    from .progress import Progress

    if not is_power_of_two(args.cells) or args.cells < 2:
        raise UserError(f"--cells: {args.cells} is not a power of two (at least 2)")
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
    _write(path, dumps(doc) + "\n", exclusive=not args.force)
    print(f"{path}: layout id {layout.layout_id}")
    return 0


def _show(args) -> int:
    from .layout import LayoutInvalid, load_layout
    from .layout.draw import write_png

    if not args.output.lower().endswith(".png"):
        raise UserError(f"-o {args.output}: the picture is a PNG; name it .png")
    if not args.scale > 0:
        raise UserError(f"--scale: {args.scale} must be positive")
    try:
        layout = load_layout(args.file)
    except LayoutInvalid as exc:
        return _report_invalid(exc)
    width, height = (round(s * args.scale) for s in layout.panel_mm)
    if max(width, height) > MAX_IMAGE_PX:
        raise UserError(f"--scale {args.scale:g}: {width} x {height} px is larger than {MAX_IMAGE_PX} px")
    write_png(layout, args.output, args.scale, indices=not args.no_indices)
    print(f"{args.output}: {width} x {height} px ({args.scale:g} px/mm)")
    return 0


def _export(args) -> int:
    from .layout import LayoutInvalid, load_layout

    try:
        layout = load_layout(args.file)
    except LayoutInvalid as exc:
        return _report_invalid(exc)
    if args.format == "c":
        from .layout.export_c import header as render
    elif args.format == "csv":
        from .layout.export_csv import pick_and_place as render
    else:
        from .layout.export_svg import svg as render
    _write(args.output, render(layout))
    print(f"{args.output}: {args.format} export of {layout.name} ({layout.layout_id})")
    return 0
