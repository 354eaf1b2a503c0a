"""`latpanel layout check --board stm32f4` and `make firmware`'s check against the linker.

The model (host/latpanel/layout/board_budget.py) is compared with what arm-none-eabi-gcc's linker
makes of real builds: the three shipped layouts and generated 2048-cell layouts (chain and select
addressing) are built with `make firmware BOARD=stm32f4`, each into this run's own tmp BUILD dir
(two test runs at once never share a build directory). Tolerances:
  RAM: an upper bound, at most 16 B over the linker's figure (the scan code that runs from SRAM
       varies by a few bytes with the layout). The linker's figure is what the RAM region holds,
       from the first byte of RAM to the end of .stack (alignment gaps included, as ld counts
       them), plus the NOINIT region, which is reserved whole; the regions' origins and lengths
       come from the link map.
  flash: an upper bound, at most 256 B over latpanel.bin (the code varies a little with the layout).
A generated 4096-cell layout is refused by `layout check` and by make before anything is compiled;
linked anyway (make's fw-image, past the check), ld's "overflowed by N bytes" is the model's excess.

Skipped without arm-none-eabi-gcc, unless CI is set: there the toolchain must be installed.
"""
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from latpanel.layout import load_layout
from latpanel.layout.board_budget import budget

ROOT = Path(__file__).resolve().parents[1]
RAM_GOAL = 64 * 1024  # README's size goals
FLASH_SLACK = 256
RAM_SLACK = 16  # the scan code that runs from SRAM varies a little with the layout, as the flash does
APP_SIZES = re.compile(r"application: flash (\d+) B of its 48 KB at 0x0800C000, RAM (\d+) B of 128 KB")
GENERATED = {  # name: `latpanel layout new` options
    "gen2048": ["--cells", "512", "--modules", "2x2", "--module-size", "160x160"],
    "sel2048": ["--cells", "256", "--modules", "4x2", "--module-size", "80x80", "--addressing", "select"],
    "gen4096": ["--cells", "1024", "--modules", "2x2", "--module-size", "160x160"],
}
FITTING = ["hex256", "quad1024", "rect512", "gen2048", "sel2048"]


def in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def need_arm_gcc() -> None:
    if shutil.which("arm-none-eabi-gcc") is None:
        if in_ci():
            pytest.fail("arm-none-eabi-gcc is not installed and CI is set: the firmware's sizes must be checked")
        pytest.skip("arm-none-eabi-gcc is not installed (Debian gcc-arm-none-eabi; `make setup` installs it)")


def run(args, timeout=600) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    return subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)


def latpanel(*args: str) -> subprocess.CompletedProcess:
    return run([sys.executable, "-m", "latpanel", *args], timeout=120)


@pytest.fixture(scope="module")
def layouts(tmp_path_factory) -> dict[str, Path]:
    """Every layout of the test by name: the shipped ones and the generated ones."""
    folder = tmp_path_factory.mktemp("layouts")
    paths = {name: ROOT / "hw_layouts" / f"{name}.json" for name in ("hex256", "quad1024", "rect512")}
    for name, options in GENERATED.items():
        path = folder / f"{name}.json"
        r = latpanel("layout", "new", name, *options, "-o", str(path))
        assert r.returncode == 0, r.stderr
        paths[name] = path
    return paths


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("build")


def make_firmware(layout: Path, build: Path, target: str = "firmware") -> subprocess.CompletedProcess:
    return run(["make", "--no-print-directory", target, "BOARD=stm32f4", f"LAYOUT={layout}", f"BUILD={build}"])


def memory_regions(map_file: Path) -> dict[str, tuple[int, int]]:
    """The link map's "Memory Configuration": region name -> (origin, length), as ld evaluated them."""
    text = map_file.read_text()
    table = text[text.index("Memory Configuration"):text.index("Linker script and memory map")]
    return {m.group(1): (int(m.group(2), 16), int(m.group(3), 16))
            for m in re.finditer(r"^(\w+)\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)", table, re.M)}


def sections(elf: Path) -> dict[str, tuple[int, int]]:
    """arm-none-eabi-size -A: section -> (size, address)."""
    out = run(["arm-none-eabi-size", "-A", str(elf)]).stdout
    return {m.group(1): (int(m.group(2)), int(m.group(3)))
            for m in re.finditer(r"^(\.\S+)\s+(\d+)\s+(\d+)$", out, re.M)}


@pytest.mark.parametrize("name", FITTING)
def test_model_matches_the_linker(name, layouts, build_dir):
    need_arm_gcc()
    r = make_firmware(layouts[name], build_dir)
    assert r.returncode == 0, f"make firmware failed:\n{r.stdout}\n{r.stderr}"
    out = build_dir / "firmware" / f"stm32f4-{name}"
    regions = memory_regions(out / "latpanel.map")
    sec = sections(out / "latpanel.elf")
    ram_origin = regions["RAM"][0]
    stack_size, stack_at = sec[".stack"]
    linker_ram = stack_at + stack_size - ram_origin + regions["NOINIT"][1]
    linker_flash = (out / "latpanel.bin").stat().st_size

    model = budget(load_layout(str(layouts[name])), "stm32f4")
    assert linker_ram <= model.ram <= linker_ram + RAM_SLACK, f"{name}: model {model.ram} B RAM, linker {linker_ram} B"
    assert linker_flash <= model.flash <= linker_flash + FLASH_SLACK, \
        f"{name}: model {model.flash} B flash, linker {linker_flash} B"
    assert model.flash_limit == regions["APP"][1]
    assert model.ram_limit == regions["RAM"][1] + regions["NOINIT"][1]

    # make states the estimate before compiling and warns exactly when the linked RAM is over the goal
    sizes = APP_SIZES.search(r.stdout)
    assert sizes, r.stdout
    assert re.search(r"^  SIZE stm32f4: needs [\d.]+ KB flash / [\d.]+ KB RAM of the board's 48 KB / 128 KB$",
                     r.stdout, re.M), r.stdout
    over_goal = int(sizes.group(2)) > RAM_GOAL
    assert ("over the project's 64 KB goal" in r.stderr) == over_goal, r.stderr


def test_check_refuses_the_4096_cell_layout(layouts):
    r = latpanel("layout", "check", str(layouts["gen4096"]), "--board", "stm32f4")
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    assert re.fullmatch(rf"latpanel: error: {re.escape(str(layouts['gen4096']))}: does not fit stm32f4: it needs "
                        r"[\d.]+ KB RAM, \d+ B more than the board's 128 KB", lines[0]), lines[0]

    r = latpanel("layout", "check", str(layouts["gen4096"]), "--board", "stm32f4", "--json")
    assert r.returncode == 2
    report = json.loads(r.stdout)
    assert report["ok"] is False and len(report["errors"]) == 1 and "does not fit stm32f4" in report["errors"][0]


def test_host_board_has_no_limit(layouts):
    r = latpanel("layout", "check", str(layouts["gen4096"]), "--board", "host")
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[-1].startswith("host: no flash or RAM limit")


def test_check_states_the_fitting_layouts_needs(layouts):
    r = latpanel("layout", "check", str(layouts["gen2048"]), "--board", "stm32f4", "--json")
    assert r.returncode == 0, r.stderr
    board = json.loads(r.stdout)["board"]
    assert board["fits"] is True and (board["flash_limit"], board["ram_limit"]) == (48 * 1024, 128 * 1024)
    assert board["ram"] > RAM_GOAL and len(board["warnings"]) == 1
    assert r.stderr.startswith("latpanel: warning: stm32f4:") and "64 KB goal" in r.stderr


def test_make_stops_before_compiling_and_the_excess_is_lds(layouts, build_dir):
    need_arm_gcc()
    layout = layouts["gen4096"]
    r = make_firmware(layout, build_dir)
    assert r.returncode != 0
    assert "  CC " not in r.stdout and "  LD " not in r.stdout, r.stdout
    ours = [line for line in r.stderr.splitlines() if not line.startswith("make: ***")]
    assert len(ours) == 1 and ours[0].startswith(f"make firmware: {layout}: does not fit stm32f4: it needs "), r.stderr
    out = build_dir / "firmware" / "stm32f4-gen4096"
    assert not (out / "obj").exists() and not (out / "latpanel.elf").exists()

    # Linked past the check (the header by hand, then make's image target): ld's own figure.
    out.mkdir(parents=True, exist_ok=True)
    r = latpanel("layout", "export", str(layout), "--format", "c", "-o", str(out / "lp_layout.h"))
    assert r.returncode == 0, r.stderr
    r = make_firmware(layout, build_dir, target="fw-image")
    overflow = re.search(r"region `RAM' overflowed by (\d+) bytes", r.stderr)
    assert r.returncode != 0 and overflow, f"the link did not overflow RAM:\n{r.stdout}\n{r.stderr}"
    model = budget(load_layout(str(layout)), "stm32f4")
    excess = model.ram - model.ram_limit
    assert int(overflow.group(1)) <= excess <= int(overflow.group(1)) + RAM_SLACK
    assert model.flash <= model.flash_limit


def test_the_port_limits_are_drive_c_s():
    from latpanel.layout.board_budget import STM32F4_ADDRESS_LINES

    drive = (ROOT / "firmware" / "ports" / "stm32f4" / "drive.c").read_text()
    mask = int(re.search(r"#define ADDRESS_MASK (0x[0-9A-Fa-f]+)u", drive).group(1), 16)
    assert mask == (1 << STM32F4_ADDRESS_LINES) - 1 and "PC0..PC7" in drive


@pytest.mark.parametrize("options, phrase", [
    (["--cells", "256", "--modules", "1x1", "--module-size", "160x160", "--channels", "4", "--color-order", "RGBW"],
     "4 channels per cell, but the STM32F4 port drives 3"),
    # 16 scan lines (4 address bits) and 64 selected modules (6 select bits): 10 lines, the port has 8
    (["--cells", "256", "--modules", "8x8", "--module-size", "80x80", "--addressing", "select"],
     "10 address and select lines (4 + 6), but the STM32F4 port has 8 (PC0..PC7)"),
])
def test_layout_check_refuses_what_the_stm32f4_port_cannot_drive(tmp_path, options, phrase):
    path = tmp_path / "panel.json"
    r = latpanel("layout", "new", "panel", *options, "-o", str(path))
    assert r.returncode == 0, r.stderr
    r = latpanel("layout", "check", str(path), "--board", "stm32f4")
    assert r.returncode == 2 and phrase in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert latpanel("layout", "check", str(path), "--board", "host").returncode == 0  # the host port has no pins


def test_a_row_longer_than_one_dma_transfer_is_refused_naming_the_limit():
    """drive.c shifts a row as one DMA2 transfer, whose count register DMA_SxNDTR is 16 bits (RM0090
    10.5.6): 65 535 bytes. A chain-addressed layout of 256 modules with 2048 chain bits each has
    rows of 256 x 2048 = 524 288 bits = 65 536 bytes, one too many; 255 modules fit."""
    from types import SimpleNamespace

    from latpanel.layout.board_budget import stm32f4_drive_problems

    def layout(modules):
        return SimpleNamespace(channels=3, scan_lines=16, addressing="chain", select_bits=0,
                               module_count=modules, drive={"chain": {"length": 2048}})

    assert not any("DMA2" in p for p in stm32f4_drive_problems(layout(255)))
    problems = [p for p in stm32f4_drive_problems(layout(256)) if "DMA2" in p]
    assert problems == ["a row's chain of 524288 bits (65536 B), but the STM32F4 port shifts a row in one DMA2 "
                        "transfer of at most 65535 B (DMA_SxNDTR)"]
