"""Power cuts at random emulated instants of a firmware update on the emulated STM32F405
(latpanel.emu): how many of the boards they leave come up and take the update again.

`make firmware BOARD=stm32f4` gives latpanel-full.bin and latpanel.lpfw for the layout; the update
goes to an image one version newer with 12 KB more payload (latpanel.emu.power_cut.newer_image, the
one tests/test_emu_update.py flashes), so the bootloader erases and writes sectors. The update is
recorded once (`latpanel flash` in-process over sim://, the FLASH interface model's operations in
emulated time), then --cuts power cuts are drawn over it as the test draws them (power_cut.
random_cuts; --seed 1913 gives the test's first 20). For every cut: the board powered up on the
flash the cut leaves must answer INFO, from its bootloader or from the application with the old or
the new version; then (every cut, or every --recover-every K-th) the update again on that board
(the in-process Updater, what `latpanel flash` runs) must complete, and a board powered up after it
must run the new version.

Figure: cuts that came up and recovered (a cut whose recovery was not run counts when it came up),
next to the cuts attempted (ratio 1 when every board came up). Also printed: how many came up in
the bootloader, in the old and in the new application, and emulated seconds per wall second over
all the power-ups and updates. Exit status 1 when any cut failed, naming its instant and the flash
file kept for inspection (latpanel sim --board stm32f4 --flash-file FILE runs it again).
"""
from __future__ import annotations

import argparse
import json
import random
import shutil
import sys
import tempfile
import time
from pathlib import Path

from benchlib import emit, record
from qemu_stream import build

ROOT = Path(__file__).resolve().parents[1]
POWER_UP_MS = 400  # emulated time a powered-up board has to answer INFO (the test's too)


def check_cut(k: int, flash: bytes, work: Path, layout: Path, newer: Path, versions: dict, recover: bool) -> dict:
    """Power up on the flash the cut left and, when `recover`, update again: {"outcome", "failure"
    (None when it came up and recovered), "emulated_s", "files"}."""
    from latpanel.emu.power_cut import power_up, record_update
    from latpanel.flash.image import version_text
    from latpanel.protocol.constants import InfoFlag

    cut_file, board_file = work / f"cut{k}.bin", work / f"cut{k}-board.bin"
    cut_file.write_bytes(flash)  # as the cut left it; the board file is what the board then did to it
    board_file.write_bytes(flash)
    result = {"outcome": None, "failure": None, "emulated_s": 0.0, "files": (cut_file, board_file)}
    try:
        info, ns = power_up(board_file, layout, POWER_UP_MS)
        result["emulated_s"] += ns / 1e9
        if info is None:
            result["failure"] = f"no INFO within {POWER_UP_MS} emulated ms of power-up"
            return result
        if info.flags & InfoFlag.IN_BOOTLOADER:
            result["outcome"] = "bootloader"
        elif info.firmware_version in versions.values():
            result["outcome"] = next(name for name, v in versions.items() if v == info.firmware_version)
        else:
            result["outcome"] = f"application {version_text(info.firmware_version)}"
            result["failure"] = f"the application reports version {version_text(info.firmware_version)}"
            return result
        if not recover:
            return result
        update = record_update(layout, board_file, newer)
        result["emulated_s"] += update.emulated_s
        info, ns = power_up(board_file, layout, POWER_UP_MS)
        result["emulated_s"] += ns / 1e9
        if info is None or info.flags & InfoFlag.IN_BOOTLOADER or info.firmware_version != versions["new"]:
            seen = "no INFO" if info is None else "the bootloader" if info.flags & InfoFlag.IN_BOOTLOADER \
                else f"version {version_text(info.firmware_version)}"
            result["failure"] = f"after the recovery update a power-up gives {seen}, not the new application"
        else:
            result["recovered"] = True
    except Exception as exc:  # the board or the update failed: this cut's failure, the others go on
        result["failure"] = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layout", default="hex256", help="a layout in hw_layouts/ (default hex256)")
    ap.add_argument("--cuts", type=int, default=100, help="power cuts (default 100)")
    ap.add_argument("--seed", type=int, default=1913, help="the cuts' seed (default 1913, the test's)")
    ap.add_argument("--recover-every", type=int, default=1, metavar="K",
                    help="run the recovery update after every K-th cut (default 1: after every cut)")
    ap.add_argument("--build-dir", type=Path, default=None,
                    help="make's BUILD (default: a new temporary directory, removed at the end)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.cuts < 1 or args.recover_every < 1:
        ap.error("--cuts and --recover-every must be at least 1")

    layout = ROOT / "hw_layouts" / f"{args.layout}.json"
    work = Path(tempfile.mkdtemp(prefix="emu_power_cuts-"))
    try:
        failures = run(args, layout, work)
    finally:
        if not failures_kept(work):
            shutil.rmtree(work, ignore_errors=True)
    if failures:
        lines = [f"cut {k + 1} at {t_ps} ps ({t_ps / 1e9:.3f} emulated ms): {r['failure']}; the flash it left: "
                 f"{r['files'][0]}, after the board ran on it: {r['files'][1]}" for k, t_ps, r in failures]
        raise SystemExit(f"{len(failures)} of {args.cuts} power cuts failed (files kept in {work}):\n"
                         + "\n".join(lines))


def failures_kept(work: Path) -> bool:
    """A failed cut leaves its flash files in the work directory (the passed ones are removed)."""
    return any(work.glob("cut*.bin"))


def run(args, layout: Path, work: Path) -> list:
    """Builds, records the update, cuts and checks; prints the figures; returns the failed cuts."""
    from latpanel.emu.power_cut import newer_image, random_cuts, record_update
    from latpanel.flash.image import read_image, version_text

    failures = []
    with tempfile.TemporaryDirectory(prefix="emu_power_cuts-build-") as temp:
        build_dir = args.build_dir.resolve() if args.build_dir else Path(temp)
        print(f"{args.layout}: building the STM32F4 firmware ...", file=sys.stderr, flush=True)
        full = build(args.layout, build_dir)
        built = read_image((full.parent / "latpanel.lpfw").read_bytes())
        newer = work / "newer.lpfw"
        newer.write_bytes(newer_image(built))
        versions = {"old": built.firmware_version, "new": built.firmware_version + 1}
        w0 = time.perf_counter()
        update = record_update(layout, work / "recorded.bin", newer, board_image=full)
        emulated_s = update.emulated_s
        ops = update.operations
        print(f"{args.layout}: update {version_text(versions['old'])} -> {version_text(versions['new'])} "
              f"recorded: {len(ops)} flash operations from {min(op[4] for op in ops) / 1e9:.1f} to "
              f"{max(op[5] for op in ops) / 1e9:.1f} emulated ms; {args.cuts} cuts (seed {args.seed})",
              file=sys.stderr, flush=True)
        counts = {"bootloader": 0, "old": 0, "new": 0}
        passed = recovered = 0
        for k, (t_ps, flash) in enumerate(random_cuts(update, args.cuts, random.Random(args.seed))):
            recover = k % args.recover_every == 0
            r = check_cut(k, flash, work, layout, newer, versions, recover)
            emulated_s += r["emulated_s"]
            if r["outcome"] in counts:
                counts[r["outcome"]] += 1
            came_up = {"bootloader": "in the bootloader", "old": "in the old application",
                       "new": "in the new application"}.get(r["outcome"], r["outcome"] or "with nothing")
            if r["failure"] is None:
                passed += 1
                recovered += bool(r.get("recovered"))
                for f in r["files"]:
                    f.unlink()
                status = "recovered" if r.get("recovered") else "not updated (--recover-every)"
            else:
                failures.append((k, t_ps, r))
                status = f"FAILED: {r['failure']}"
            print(f"cut {k + 1}/{args.cuts} at {t_ps / 1e9:.3f} emulated ms: came up {came_up}; {status}",
                  file=sys.stderr, flush=True)
        wall_s = time.perf_counter() - w0
    records = [record(f"emu_power_cuts_came_up_{args.layout}", passed, "cuts", "cuts attempted", args.cuts,
                      passed / args.cuts),
               record(f"emu_speed_power_cuts_{args.layout}", emulated_s / wall_s, "emulated s/wall s",
                      "real time", 1.0, emulated_s / wall_s)]
    summary = {"layout": args.layout, "cuts": args.cuts, "seed": args.seed, "came_up_and_recovered": passed,
               "recovered": recovered, "came_up_in": counts, "failed": len(failures),
               "emulated_s": emulated_s, "wall_s": wall_s}
    line = (f"{args.layout}: {args.cuts} cuts came up in the bootloader {counts['bootloader']}, the old application "
            f"{counts['old']}, the new application {counts['new']}; {recovered} recovery updates completed; "
            f"{len(failures)} failed; {emulated_s:.2f} emulated s in {wall_s:.1f} s wall")
    print(json.dumps(summary) if args.json else line, file=sys.stderr if args.json else sys.stdout)
    emit(records, args.json)
    return failures


if __name__ == "__main__":
    main()
