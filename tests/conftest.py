"""Settings every test shares."""
import pytest


@pytest.fixture(autouse=True, scope="session")
def _operator_cache(tmp_path_factory):
    """Tests never read or write the user's resampling-operator cache (~/.cache/latpanel): a run
    gets a folder of its own, which the subprocesses it starts inherit through the environment."""
    mp = pytest.MonkeyPatch()
    mp.setenv("LATPANEL_CACHE_DIR", str(tmp_path_factory.mktemp("latpanel-cache")))
    yield
    mp.undo()
