import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
GENERATED = ROOT / "generated"


def _run_root() -> Path:
    """A folder common to the xdist workers of this run (the parent of each worker's basetemp)."""
    import tempfile

    base = Path(os.environ.get("PYTEST_APOGEN_RUN") or tempfile.mkdtemp(prefix="apogen-tests-"))
    os.environ["PYTEST_APOGEN_RUN"] = str(base)  # inherited by the xdist workers
    return base


# The tests never read or write the user's cache: derivations, cffi builds and scenario
# generations of this run live in one folder shared by its workers (and by the CLI subprocesses).
os.environ["APOGEN_CACHE"] = str(_run_root() / "cache")


@pytest.fixture(scope="session")
def lib():
    """The committed generated/ tree (double precision), built with cffi."""
    from apogen.harness.build.library import Library

    return Library(GENERATED)


def _shared(tmp_path_factory, name, make):
    """A folder made once per test run and shared by the pytest-xdist workers (a generation
    costs about a minute; each worker would otherwise make its own): the first worker to take
    the lock makes it, the others wait and reuse it."""
    import fcntl

    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # common to the workers of this run
    out = root / name
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (out / "manifest.json").is_file():
            make(out)
    return out


@pytest.fixture(scope="session")
def float_dir(tmp_path_factory):
    """A float-precision generation in a temporary folder (the test is about generation)."""
    import apogen
    from apogen.config import Config

    return _shared(tmp_path_factory, "gen-float", lambda out: apogen.generate(Config(precision="float"), out))


@pytest.fixture(scope="session")
def fresh_tree(tmp_path_factory):
    """One cold `apogen generate --no-cache` through the command line (the registry entries
    derived in parallel worker processes), under a fixed hash seed, into a temporary folder (the
    generation tests share it) that holds the committed measurement record, an input of the
    generation like the configuration (apogen.measured). It also fills this run's derivation
    cache."""
    def make(out):
        import shutil

        out.mkdir(parents=True, exist_ok=True)
        shutil.copy(GENERATED / "measured.json", out / "measured.json")
        res = run_cli("generate", "--quiet", "--no-cache", "--out", str(out), env={"PYTHONHASHSEED": "987654"})
        assert res.returncode == 0, res.stderr

    return _shared(tmp_path_factory, "gen-fresh", make)


@pytest.fixture(scope="session")
def flib(float_dir):
    from apogen.harness.build.library import Library

    return Library(float_dir)


@pytest.fixture
def rng():
    return np.random.default_rng(20111)


def run_cli(*args, env=None, cwd=None):
    e = dict(os.environ)
    if env:
        e.update(env)
    return subprocess.run([sys.executable, "-m", "apogen", *args], capture_output=True, text=True,
                          env=e, cwd=cwd or ROOT)


def pytest_unconfigure(config):
    """The controller (not an xdist worker) removes this run's folder."""
    if not os.environ.get("PYTEST_XDIST_WORKER") and not hasattr(config, "workerinput"):
        import shutil

        shutil.rmtree(_run_root(), ignore_errors=True)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Tests on the same temporary generation run on one xdist worker (with --dist loadgroup,
    set in pyproject.toml), so the other worker goes on with the rest meanwhile. A test of the
    float tree needs a cold float generation (about a minute of the two cores): the float tests
    run in the slow tier, which `.ci/run` also runs."""
    groups = {"float_dir": "gen-float", "flib": "gen-float", "fresh_tree": "gen-fresh"}
    for item in items:
        names = set(getattr(item, "fixturenames", ()))
        for fixture, group in groups.items():
            if fixture in names:
                item.add_marker(pytest.mark.xdist_group(group))
                break
        if {"float_dir", "flib"} & names:
            item.add_marker(pytest.mark.slow)
