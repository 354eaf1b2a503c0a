"""`make firmware` for the tests, into this test run's own build folder (BUILD=, made by conftest),
so two runs at once, in one checkout or two, never write the same files."""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV = "LATPANEL_TEST_BUILD"


def build_root() -> Path:
    return Path(os.environ[ENV])


def make_firmware(board: str, layout: str | os.PathLike, timeout: float = 600) -> tuple[Path, str]:
    """Builds BOARD=board for the layout: (its output folder, make's stdout); fails the test with
    make's output when the build fails."""
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    r = subprocess.run(["make", "--no-print-directory", "firmware", f"BOARD={board}", f"LAYOUT={layout}",
                        f"BUILD={build_root()}"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"make firmware failed:\n{r.stdout}\n{r.stderr}"
    return build_root() / "firmware" / f"{board}-{Path(layout).stem}", r.stdout
