"""Semantic checks of a schema-valid layout document: the rules JSON Schema cannot express.

Each problem is one line `PATH: message` saying what is wrong and what was expected. A check whose
inputs are already wrong is skipped, so one mistake gives one message, not a cascade.
"""
from __future__ import annotations

from math import gcd

from ..lattice import point_count
from .demux import expand_rule
from .order import expand_order


def is_power_of_two(k: int) -> bool:
    return k > 0 and k & (k - 1) == 0


def _module_problems(module: dict) -> list[str]:
    n, lat = module["cells"], module["lattice"]
    g = lat["g"]
    problems = []
    if not is_power_of_two(n):
        problems.append(f"module.cells: {n} is not a power of two")
    bad_g = [k for k in (0, 1) if g[k] >= n]
    problems += [f"module.lattice.g[{k}]: {g[k]} is outside [0, {n})" for k in bad_g]
    if not bad_g and point_count(n, g) != n:
        problems.append(f"module.lattice.g: ({g[0]}, {g[1]}) gives only {point_count(n, g)} distinct points, not {n}")
    family = lat["family"]
    if family in ("korobov", "coprime") and g[0] != 1:
        problems.append(f"module.lattice.family: {family} needs g = (1, a), not ({g[0]}, {g[1]})")
    elif family == "coprime" and gcd(g[1], n) != 1:
        problems.append(f"module.lattice.family: coprime needs gcd(a, n) = 1, but gcd({g[1]}, {n}) = {gcd(g[1], n)}")
    return problems


def _modules_problems(modules: dict) -> list[str]:
    cols, rows = modules["grid"]
    count = cols * rows
    problems = []
    if modules["addressing"] == "select":
        if "select_bits" not in modules:
            problems.append('modules.select_bits: required with addressing "select"')
        elif count != 1 << modules["select_bits"]:
            k = modules["select_bits"]
            problems.append(f"modules.grid: {cols} x {rows} = {count} modules, but select_bits {k} selects exactly {1 << k}")
    elif "select_bits" in modules:
        problems.append('modules.select_bits: only allowed with addressing "select"')
    if isinstance(modules["order"], list):
        seen: dict[tuple[int, int], int] = {}
        for k, pos in enumerate(expand_order(modules["order"], modules["grid"])):
            if pos[0] >= cols or pos[1] >= rows:
                problems.append(f"modules.order[{k}]: [{pos[0]}, {pos[1]}] is outside the {cols} x {rows} grid")
            elif pos in seen:
                problems.append(f"modules.order: [{pos[0]}, {pos[1]}] appears twice (entries {seen[pos]} and {k})")
            else:
                seen[pos] = k
        problems += [f"modules.order: grid position [{c}, {r}] is missing"
                     for r in range(rows) for c in range(cols) if (c, r) not in seen]
    return problems


def _drive_problems(doc: dict) -> list[str]:
    n, drive = doc["module"]["cells"], doc["drive"]
    lines, bits, chain = drive["scan_lines"], drive["address_bits"], drive["chain"]
    columns, channels, colours = chain["columns"], chain["channels_per_cell"], chain["color_order"]
    problems = []
    if not is_power_of_two(lines):
        problems.append(f"drive.scan_lines: {lines} is not a power of two")
    elif lines != 1 << bits:
        need = lines.bit_length() - 1
        problems.append(f"drive.address_bits: {lines} scan lines need {need} address bits, not {bits}")
    if lines * columns != n:
        problems.append(f"drive.chain.columns: {lines} scan lines x {columns} columns = {lines * columns}, "
                        f"not the module's {n} cells")
    if chain["length"] != columns * channels:
        problems.append(f"drive.chain.length: {chain['length']} bits, but {columns} columns x {channels} channels "
                        f"need {columns * channels}")
    repeated = sorted({c for c in colours if colours.count(c) > 1})
    if repeated:
        problems.append(f"drive.chain.color_order: \"{colours}\" repeats {', '.join(repeated)}")
    if len(colours) != channels:
        problems.append(f"drive.chain.color_order: \"{colours}\" names {len(colours)} channels, "
                        f"but channels_per_cell is {channels}")
    ma = doc["power"]["ma_per_channel"]
    if len(ma) != channels:
        problems.append(f"power.ma_per_channel: {len(ma)} values, but channels_per_cell is {channels}")
    return problems


def _table_problems(table, lines: int, columns: int, n: int) -> list[str]:
    problems = []
    if len(table) != n:
        problems.append(f"demux_map.table: {len(table)} entries, but the module has {n} cells")
    owner: dict[tuple[int, int], int] = {}
    for i, (line, pos) in enumerate(table):
        if line >= lines:
            problems.append(f"demux_map.table[{i}]: scan line {line} is outside [0, {lines})")
        if pos >= columns:
            problems.append(f"demux_map.table[{i}]: chain position {pos} is outside [0, {columns})")
        if (line, pos) in owner:
            problems.append(f"demux_map.table: cells {owner[line, pos]} and {i} both map to scan line {line}, "
                            f"chain position {pos}")
        else:
            owner[line, pos] = i
    return problems


def semantic_problems(doc: dict) -> list[str]:
    """Every semantic problem of a document that already passed the schema."""
    problems = _module_problems(doc["module"]) + _modules_problems(doc["modules"]) + _drive_problems(doc)
    demux = doc["demux_map"]
    if "table" in demux:
        drive = doc["drive"]
        problems += _table_problems(demux["table"], drive["scan_lines"], drive["chain"]["columns"], doc["module"]["cells"])
    return problems


def explicit_table(doc: dict) -> list[tuple[int, int]]:
    """The demux map of a valid document as a table, whether it was written as a rule or a table."""
    demux, module = doc["demux_map"], doc["module"]
    if "table" in demux:
        return [(line, pos) for line, pos in demux["table"]]
    lat = module["lattice"]
    return expand_rule(demux["rule"], module["cells"], lat["g"], lat["shift"], doc["drive"]["chain"]["columns"])
