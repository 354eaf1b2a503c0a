"""On CI (CI=true, as .ci/run sets it) a test that would skip for a missing tool fails instead, so a
suite cannot vanish there; elsewhere it skips. Checked by running pytest on a tiny suite that uses
this project's conftest.py."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SUITE = '''import pytest
def test_needs_a_tool():
    pytest.skip("frobnicator not installed")
def test_needs_a_module():
    pytest.importorskip("no_such_module_here")
def test_skips_for_another_reason():
    pytest.skip("only on Tuesdays")
'''


def run(tmp_path: Path, ci: str | None) -> str:
    shutil.copy(HERE / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "test_probe.py").write_text(SUITE)
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    if ci is not None:
        env["CI"] = ci
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(tmp_path)],
                       capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120)
    return r.stdout.strip().splitlines()[-1]


def test_missing_tools_fail_on_ci_and_skip_elsewhere(tmp_path):
    assert run(tmp_path, "true").startswith("2 failed, 1 skipped")
    assert run(tmp_path, None).startswith("3 skipped")
