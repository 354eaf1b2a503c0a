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
