"""A wheel built from a clean clone, installed into a fresh virtual environment, used from an empty
folder: the way a GN&C team meets apogen (slow tier: it builds, installs and generates cold)."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import GENERATED, ROOT

pytestmark = [pytest.mark.slow, pytest.mark.timeout(1800)]


def _run(cmd, cwd, env, timeout=900):
    res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert res.returncode == 0, f"{' '.join(map(str, cmd))} failed ({res.returncode}):\n{res.stdout}\n{res.stderr}"
    return res


def _site_files(venv: Path) -> set[str]:
    site = next(venv.glob("lib/python*/site-packages"))
    return {str(p.relative_to(site)) for p in site.rglob("*") if "__pycache__" not in p.parts}


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(venv, env): apogen's wheel from a clone of this checkout's HEAD, installed without its
    dependencies into a venv that sees the machine's packages (no download)."""
    tmp = tmp_path_factory.mktemp("install")
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST")}
    env["APOGEN_CACHE"] = str(tmp / "cache")
    clone = tmp / "clone"
    _run(["git", "clone", "-q", "--no-hardlinks", str(ROOT), str(clone)], tmp, env)
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(tmp / "dist"),
          str(clone)], tmp, env)
    wheel = next((tmp / "dist").glob("apogen-*.whl"))
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], tmp, env)
    _run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)], tmp, env)
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env['PATH']}"
    return venv, env, clone


def test_the_wheel_holds_one_namespace_and_the_templates(installed):
    venv, env, _ = installed
    files = _site_files(venv)
    tops = {f.split("/")[0] for f in files if not f.startswith(("_", "apogen-"))}
    assert "apogen" in tops and "derive" not in tops and "harness" not in tops, sorted(tops)
    for must in ("apogen/derive/registry.py", "apogen/harness/sim/plant.py", "apogen/templates/family.c.j2"):
        assert must in files


def test_init_then_generate_from_an_empty_folder_reproduces_the_committed_tree(installed, tmp_path):
    venv, env, clone = installed
    before = _site_files(venv)
    proj = tmp_path / "my_spacecraft"
    proj.mkdir()
    res = _run(["python", "-m", "apogen", "--version"], proj, env)
    assert res.stdout.startswith("apogen ")
    res = _run(["python", "-c", "import apogen; print(apogen.__file__)"], proj, env)
    assert str(venv) in res.stdout  # the installed copy, not the checkout
    _run(["apogen", "init"], proj, env)
    (proj / "generated").mkdir()
    (proj / "generated" / "my_notes.txt").write_text("the user's\n")
    # the committed measurement record: an input of the generation (apogen.measured)
    (proj / "generated" / "measured.json").write_bytes((clone / "generated" / "measured.json").read_bytes())
    res = _run(["apogen", "generate"], proj, env)
    assert "deriving" in res.stderr  # cold: timestamped stage lines, not a terminal
    out = proj / "generated"
    assert (out / "my_notes.txt").read_text() == "the user's\n"
    committed = clone / "generated"
    assert sorted(p.name for p in committed.iterdir()) == sorted(p.name for p in out.iterdir() if p.name != "my_notes.txt")
    for p in committed.iterdir():
        assert (out / p.name).read_bytes() == p.read_bytes(), p.name
    assert (GENERATED / "manifest.json").read_bytes() == (out / "manifest.json").read_bytes()
    res = _run(["apogen", "generate", "--check"], proj, env, timeout=120)
    res = _run(["apogen", "list", "--only", "cwh"], proj, env, timeout=120)
    assert "apo_cwh_stm" in res.stdout
    # the harness commands, briefly, on the project's generated/
    res = _run(["apogen", "validate", "--precision", "double", "--cases", "2", "--quiet"], proj, env)
    assert "within target" in res.stdout
    res = _run(["apogen", "simulate", "final_approach", "--t-end", "1", "--quiet", "--ideal", "--out", "sim"], proj, env)
    assert (proj / "sim").is_dir()
    res = _run(["apogen", "bench", "--suite", "kernels", "--calls", "2000", "--only", "cwh_stm", "--quiet"], proj, env)
    assert "cwh_stm" in res.stdout
    assert _site_files(venv) == before, "something was written into site-packages"
