import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
GENERATED = ROOT / "generated"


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
    from apogen.cli import render
    from apogen.config import Config
    from apogen.emit import write_tree

    return _shared(tmp_path_factory, "gen-float",
                   lambda out: write_tree(render(Config(precision="float"), progress=False), out))


@pytest.fixture(scope="session")
def fresh_tree(tmp_path_factory):
    """One `apogen generate` through the command line, under a fixed hash seed, into a temporary
    folder (the generation tests share it)."""
    def make(out):
        res = run_cli("generate", "--quiet", "--out", str(out), env={"PYTHONHASHSEED": "987654"})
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
    return subprocess.run([sys.executable, "-m", "apogen.cli", *args], capture_output=True, text=True,
                          env=e, cwd=cwd or ROOT)


def pytest_collection_modifyitems(config, items):
    """Tests on the same temporary generation run on one xdist worker (with --dist loadgroup,
    set in pyproject.toml), so the other worker goes on with the rest meanwhile."""
    groups = {"float_dir": "gen-float", "flib": "gen-float", "fresh_tree": "gen-fresh"}
    for item in items:
        for fixture, group in groups.items():
            if fixture in getattr(item, "fixturenames", ()):
                item.add_marker(pytest.mark.xdist_group(group))
                break
