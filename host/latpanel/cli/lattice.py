"""`latpanel lattice ...`: search, net, show."""
from __future__ import annotations

import json
from fractions import Fraction

from .arg_types import positive
from ..errors import UserError
from ..outputs import MAX_PICTURE_PX, PICTURE, formats_text

MAX_SEARCH_CELLS = 1 << 26  # the Korobov search holds n/2 int64 values per array: ~0.5 GB here
MAX_NET_BASE = 128  # 0.1 s here: O(b^2) per candidate (bench/lattice_net.py)
MIN_HEIGHT_PX = 100  # lattice show: 40 px margins around at least 20 px of lattice


def parse_aspect(text: str):
    from ..lattice.norm import Aspect

    parts = text.replace("x", ":").split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        return Aspect.of(parts[0], parts[1])
    except (ValueError, ZeroDivisionError):
        raise UserError(f"--aspect {text!r}: expected W:H with positive numbers, e.g. 2:1") from None


def parse_pair(text: str, what: str, kind=int):
    try:
        a, b = (kind(p) for p in text.split(","))
        return a, b
    except (ValueError, ZeroDivisionError):
        raise UserError(f"{what} {text!r}: expected two comma-separated numbers") from None


def configure(lattice) -> None:
    """The `latpanel lattice` parser's options and handler."""
    lattice.description = ("Rank-1 lattice geometry: maximized-minimum-distance "
                           "searches, (0,2,2)-nets, pictures.")
    sub = lattice.add_subparsers(dest="command", metavar="SUBCOMMAND", parser_class=lattice.__class__)
    sub.required = True

    p = sub.add_parser("search", help="find the maximized-minimum-distance lattice of N points",
                       description="Search the lattice of N points with the largest minimum distance. "
                                   "Ties go to the smallest a, then the lexicographically smallest g.")
    p.add_argument("--cells", "-n", type=positive(int), required=True, metavar="N", help="number of points")
    p.add_argument("--family", choices=("korobov", "coprime", "general"), default="korobov",
                   help="korobov: g=(1,a); coprime: also gcd(n,a)=1; general: every rank-1 lattice")
    p.add_argument("--aspect", default="1:1", metavar="W:H",
                   help="search on a W:H rectangle with its weighted norm (default 1:1)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(handler=cmd_search)

    p = sub.add_parser("net", help="the shifted Korobov lattice that is a (0,2,2)-net in base B",
                       description="For base B: the Korobov lattice with n = B^2 points and the largest "
                                   "minimum distance that some shift n*Delta in [0,B)^2 makes a "
                                   "(0,2,2)-net (paper Table 1).")
    p.add_argument("--base", "-b", type=positive(int), required=True, metavar="B")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(handler=cmd_net)

    p = sub.add_parser("show", help="draw a lattice: points, Voronoi cells, basis, circumcircle",
                       description="Draw a lattice like the paper's Fig. 5. Give --cells with --a or "
                                   "--g, or --cells alone to draw the search result, or --fibonacci K.")
    p.add_argument("--cells", "-n", type=positive(int), metavar="N")
    p.add_argument("--a", type=int, help="Korobov parameter: g = (1, a)")
    p.add_argument("--g", help="generator G1,G2")
    p.add_argument("--fibonacci", type=positive(int), metavar="K", help="the Fibonacci lattice F_K")
    p.add_argument("--family", choices=("korobov", "coprime", "general"), default="korobov",
                   help="family to search when neither --a nor --g is given")
    p.add_argument("--aspect", default="1:1", metavar="W:H")
    p.add_argument("--shift", metavar="S1,S2", help="shift Delta, e.g. 1/64,1/64; default none")
    p.add_argument("--centred", action="store_true", help="shift so the points are centred")
    p.add_argument("--height", type=positive(int), default=800,
                   help=f"picture height in pixels, {MIN_HEIGHT_PX} to {MAX_PICTURE_PX} (default 800)")
    p.add_argument("-o", "--output", required=True, metavar="FILE.png", help=f"the picture: {formats_text(PICTURE)}")
    p.set_defaults(handler=cmd_show)


def _search(n: int, family: str, aspect):
    from ..lattice import search
    from ..progress import Progress

    if n < 2:
        raise UserError(f"--cells {n}: a lattice needs at least 2 points")
    if n > MAX_SEARCH_CELLS:
        raise UserError(f"--cells {n}: searches are limited to {MAX_SEARCH_CELLS} points")
    with Progress(f"{family} search n={n}") as progress:
        return search(n, family, aspect, progress)


def _print(report: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(report))
        return
    g = report["g"]
    lines = [
        f"L({report['n']}, ({g[0]}, {g[1]}))" + (f"  a = {report['a']}" if report["a"] is not None else ""),
        f"  family          {report['family']} on {report['aspect'][0]}:{report['aspect'][1]}",
        f"  min_dist2       {report['min_dist2']}  (units 1/n, weighted W^2 x^2 + H^2 y^2)",
        f"  min_dist        {report['min_dist']:.6f}",
        f"  hex_ratio       {report['hex_ratio']:.6f}  (1 = hexagonal)",
        f"  covering_radius {report['covering_radius']:.6f}",
        f"  reduced basis   {report['basis'][0]}, {report['basis'][1]}",
    ]
    if "b" in report:
        lines.append(f"  (0,2,2)-net     base {report['b']}, shift n*Delta = {tuple(report['net_shift'])}")
    print("\n".join(lines))


def cmd_search(args) -> int:
    from ..lattice import Rank1Lattice

    aspect = parse_aspect(args.aspect)
    result = _search(args.cells, args.family, aspect)
    report = Rank1Lattice(result.n, result.g, aspect=aspect).report(args.family)
    report["candidates"] = result.candidates
    _print(report, args.json)
    return 0


def cmd_net(args) -> int:
    from ..lattice import Rank1Lattice
    from ..lattice.nets import net_search

    if args.base < 2:
        raise UserError(f"--base {args.base}: a net needs base 2 or more")
    if args.base > MAX_NET_BASE:
        raise UserError(f"--base {args.base}: limited to {MAX_NET_BASE} (the search is O(b^2) for each of "
                        "up to b^2/2 candidates)")
    from ..progress import Progress

    # one bar: the b^2 minimum distances, then the candidates (it jumps to the end at the first net)
    with Progress(f"(0,2,2)-net search b={args.base}") as progress:
        result = net_search(args.base, progress)
    if result is None:
        raise UserError(f"no shifted Korobov lattice with n = {args.base ** 2} is a (0,2,2)-net")
    shift = tuple(Fraction(s, result.n) for s in result.shift)
    report = Rank1Lattice(result.n, (1, result.a), shift=shift).report("korobov")
    report.update(b=result.b, net_shift=list(result.shift))  # n * shift, integers as in the paper's Table 1
    _print(report, args.json)
    return 0


def cmd_show(args) -> int:
    from ..lattice import Rank1Lattice, fibonacci
    from ..lattice.draw import draw_lattice
    from ..outputs import check_output, check_picture_size

    check_output(args.output, "-o", PICTURE)
    aspect = parse_aspect(args.aspect)
    if args.height < MIN_HEIGHT_PX:
        raise UserError(f"--height {args.height}: at least {MIN_HEIGHT_PX} px (the margins take 80)")
    check_picture_size(args.height * aspect.w / aspect.h, args.height, f"--height {args.height}")
    if args.fibonacci:
        if args.cells or args.a is not None or args.g:
            raise UserError("--fibonacci K takes no --cells, --a or --g")
        if not 2 <= args.fibonacci <= 30:
            raise UserError(f"--fibonacci {args.fibonacci}: choose K in 2..30")
        n, g = fibonacci(args.fibonacci)
    else:
        if not args.cells:
            raise UserError("give --cells N (with --a, --g, or nothing to search), or --fibonacci K")
        n = args.cells
        if args.a is not None and args.g:
            raise UserError("give --a or --g, not both")
        if args.a is not None:
            g = (1, args.a)
        elif args.g:
            g = parse_pair(args.g, "--g")
        else:
            g = _search(n, args.family, aspect).g
    if n > 20000:
        raise UserError(f"--cells {n}: too many points to draw (at most 20000)")
    lat = Rank1Lattice(n, g, aspect=aspect)
    if lat.distinct_points != n:
        raise UserError(f"g = {g} gives only {lat.distinct_points} distinct points, not {n}")
    if args.shift and args.centred:
        raise UserError("give --shift or --centred, not both")
    if args.shift:
        shift = parse_pair(args.shift, "--shift", Fraction)
        if not all(0 <= s < 1 for s in shift):
            raise UserError(f"--shift {args.shift}: each coordinate must lie in [0, 1)")
        lat = Rank1Lattice(n, g, shift, aspect)
    elif args.centred:
        lat = Rank1Lattice(n, g, lat.centred_shift(), aspect)
    draw_lattice(lat, args.output, args.height)
    print(args.output)
    return 0
