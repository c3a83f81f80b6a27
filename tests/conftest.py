import os

import matplotlib
import pytest

matplotlib.use("Agg")


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory):
    """One code-generation cache for the whole session, so each library is compiled once."""
    return tmp_path_factory.mktemp("codegen-cache")


@pytest.fixture(scope="session")
def default_cfg():
    from eyehand_casadi.config import load_config

    return load_config(None)


@pytest.fixture(autouse=True)
def _no_user_cache(monkeypatch, tmp_path_factory):
    # Never write to the developer's real cache from a test.
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path_factory.getbasetemp() / "xdg-cache"))
    yield


def pytest_configure(config):
    os.environ.setdefault("MPLBACKEND", "Agg")
