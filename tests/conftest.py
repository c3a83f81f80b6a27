import copy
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


@pytest.fixture(scope="session")
def coarse_cfg(default_cfg, cache_dir):
    """The default problem on a coarser grid (tau = 0.04 s, N = 75: still 3 s), to keep CI short; a
    fresh copy per test module is not needed: its users only read it."""
    cfg = copy.deepcopy(default_cfg)
    cfg["horizon"].update(tau=0.04, N=75)
    cfg["solver"]["verbose"] = 0
    return cfg


@pytest.fixture(autouse=True)
def _no_user_cache(monkeypatch, tmp_path_factory, cache_dir):
    # Never write to the developer's real cache from a test; the session's one code cache comes
    # from the environment, as a user's does (a config cannot name it: docs/security.md).  The
    # toolchain and scheduler variables of the developer's shell do not reach the tests.
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path_factory.getbasetemp() / "xdg-cache"))
    monkeypatch.setenv("EYEHAND_CACHE_DIR", str(cache_dir))
    for name in ("EYEHAND_CC", "EYEHAND_CFLAGS", "EYEHAND_NLP_CFLAGS", "EYEHAND_SCHEDULER"):
        monkeypatch.delenv(name, raising=False)
    yield


def pytest_configure(config):
    os.environ.setdefault("MPLBACKEND", "Agg")
