"""Settings every test shares."""
import os
import shutil
import tempfile

import pytest


def pytest_configure(config):
    """Firmware the tests build (tests/firmware_build.py) goes to this run's own folder, made
    before the test modules are imported (they name files in it) and removed at the end."""
    if "LATPANEL_TEST_BUILD" not in os.environ:
        os.environ["LATPANEL_TEST_BUILD"] = tempfile.mkdtemp(prefix="latpanel-test-build-")
        config._latpanel_build = os.environ["LATPANEL_TEST_BUILD"]


def _on_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


# A skip for a missing tool ("... not installed", a module that cannot be imported) hides a suite;
# on a developer's machine that is a choice, on CI (CI=true, what `.ci/run` sets) it is a failure.
MISSING_TOOL = ("not installed", "could not import")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.skipped and _on_ci():
        reason = str(report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr)
        if any(phrase in reason for phrase in MISSING_TOOL):
            report.outcome = "failed"
            report.longrepr = f"CI=true: a tool the test needs is missing: {reason}"


def pytest_unconfigure(config):
    folder = getattr(config, "_latpanel_build", None)
    if folder:
        shutil.rmtree(folder, ignore_errors=True)
        del os.environ["LATPANEL_TEST_BUILD"]


@pytest.fixture(autouse=True, scope="session")
def _operator_cache(tmp_path_factory):
    """Tests never read or write the user's cache (~/.cache/latpanel: operators, simulator
    libraries) or the checkout's build/: a run gets folders of its own, which the subprocesses it
    starts inherit through the environment."""
    mp = pytest.MonkeyPatch()
    mp.setenv("LATPANEL_CACHE_DIR", str(tmp_path_factory.mktemp("latpanel-cache")))
    yield
    mp.undo()
