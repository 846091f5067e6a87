"""How a GN&C team installs apogen. The slow tier builds a wheel from a clean, read-only clone,
installs it into fresh virtual environments, the core alone and with the harness extra, and uses
it from an empty folder (it builds, installs and generates cold). The default tier checks what
the command line says when an extra is missing or the derivation inputs differ.

Nothing is downloaded: each virtual environment sees exactly the distributions that the wheel
requires (the core, or the core and an extra), taken from the environment that runs the tests,
whether that is the base interpreter or a virtual environment, and nothing else of it."""
import email.parser
import json
import os
import re
import stat
import subprocess
import sys
import zipfile
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from apogen import cli
from conftest import GENERATED, ROOT, run_cli

# the modules of the harness extra
HARNESS_MODULES = ("cffi", "scipy", "casadi", "brahe", "matplotlib", "threadpoolctl")


def slow(test):
    """The slow tier, on one worker: the tests share the wheel and the cache (the core install's
    cold generation warms it)."""
    for mark in (pytest.mark.slow, pytest.mark.timeout(1800), pytest.mark.xdist_group("install")):
        test = mark(test)
    return test


def _run(cmd, cwd, env, timeout=900, status=0):
    res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert res.returncode == status, \
        f"{' '.join(map(str, cmd))} exited {res.returncode}, not {status}:\n{res.stdout}\n{res.stderr}"
    return res


def _listing(tree: Path) -> dict[str, tuple]:
    return {str(p.relative_to(tree)): (p.stat().st_mtime_ns, p.stat().st_size) for p in tree.rglob("*")}


def _site(venv: Path) -> Path:
    return next(venv.glob("lib/python*/site-packages"))


def _site_files(venv: Path) -> set[str]:
    """The names in site-packages and every file of the installed apogen."""
    site = _site(venv)
    return {p.name for p in site.iterdir()} | {
        str(p.relative_to(site)) for p in (site / "apogen").rglob("*") if "__pycache__" not in p.parts}


def _wheel_requires(wheel: Path) -> list[str]:
    with zipfile.ZipFile(wheel) as z:
        name = next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))
        return email.parser.Parser().parsestr(z.read(name).decode()).get_all("Requires-Dist") or []


def _closure(wheel: Path, extras: tuple[str, ...]) -> dict[str, metadata.Distribution]:
    """The distributions of the running environment that the wheel requires with ``extras``,
    with their own requirements, recursively (markers evaluated for this interpreter)."""
    own = _wheel_requires(wheel)

    def required(texts, extras):
        for text in texts or ():
            r = Requirement(text)
            if r.marker is None or any(r.marker.evaluate({"extra": e}) for e in (*extras, "")):
                yield r

    found, seen, todo = {}, set(), list(required(own, extras))
    while todo:
        r = todo.pop()
        key = canonicalize_name(r.name)
        if (key, frozenset(r.extras)) in seen:
            continue
        seen.add((key, frozenset(r.extras)))
        if key == "apogen":  # apogen[harness,cluster]: its own extras
            todo += required(own, tuple(r.extras))
            continue
        try:
            found[key] = dist = metadata.distribution(r.name)
        except metadata.PackageNotFoundError:
            pytest.fail(f"{r} (required by apogen{list(extras)}) is not installed in {sys.prefix}")
        todo += required(dist.requires, tuple(r.extras))
    return found


def _venv(root: Path, wheel: Path, extras: tuple[str, ...], env: dict) -> tuple[Path, dict]:
    """A virtual environment without the system's packages and without pip, the wheel installed
    in it without its dependencies, and the distributions it requires with ``extras`` linked in
    from the running environment. Returns the venv and the environment to run its commands."""
    venv = root / f"venv-{'-'.join(extras) or 'core'}"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], root, env)
    site = _site(venv)
    whole = []
    for dist in _closure(wheel, extras).values():
        if dist.files is None:  # no RECORD: the folder it lies in
            whole.append(str(dist.locate_file("")))
            continue
        for top in {f.parts[0] for f in dist.files} - {"..", "__pycache__"}:
            if not (site / top).exists() and Path(dist.locate_file(top)).exists():
                (site / top).symlink_to(dist.locate_file(top))
    if whole:
        (site / "_apogen_test_deps.pth").write_text("\n".join(whole) + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install", "-q", "--no-deps",
          "--no-index", str(wheel)], root, env)
    venv_env = dict(env, PATH=f"{venv / 'bin'}{os.pathsep}{env['PATH']}")
    return venv, venv_env


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """(wheel, clone, env, listings): apogen's wheel built from a read-only clone of this
    checkout's HEAD, the clone, a clean environment with a cache of its own, and the clone's
    listing before and after the build."""
    tmp = tmp_path_factory.mktemp("install")
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST") and k != "PYTHONPATH"}
    env["APOGEN_CACHE"] = str(tmp / "cache")
    clone = tmp / "clone"
    _run(["git", "clone", "-q", "--no-hardlinks", str(ROOT), str(clone)], tmp, env)
    modes = {p: p.stat().st_mode for p in [clone, *clone.rglob("*")] if not p.is_symlink()}
    for p in modes:  # read-only (root ignores it: the listings below tell)
        p.chmod(modes[p] & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
    before = _listing(clone)
    try:
        _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "--no-index",
              "-w", str(tmp / "dist"), str(clone)], tmp, env)
        after = _listing(clone)
    finally:
        for p, mode in modes.items():
            p.chmod(mode)
    wheel = next((tmp / "dist").glob("apogen-*.whl"))
    return wheel, clone, env, (before, after)


@pytest.fixture(scope="module")
def installed(built):
    """(venv, env, clone): the wheel with the harness extra."""
    wheel, clone, env, _ = built
    venv, venv_env = _venv(wheel.parent.parent, wheel, ("harness",), env)
    return venv, venv_env, clone


@slow
def test_a_build_from_a_read_only_checkout_writes_nothing_into_it(built):
    before, after = built[3]
    assert after == before


@slow
def test_the_wheel_holds_one_namespace_and_the_templates(installed):
    venv, env, _ = installed
    files = _site_files(venv)
    assert "derive" not in files and "harness" not in files and "templates" not in files
    for must in ("apogen/derive/registry.py", "apogen/harness/sim/plant.py", "apogen/templates/family.c.j2"):
        assert must in files


@slow
def test_the_core_install_generates_and_checks_and_names_the_extra_of_the_harness(built, tmp_path):
    wheel, clone, env, _ = built
    core = _closure(wheel, ())
    assert {"sympy", "numpy", "mpmath", "jinja2", "rich"} <= set(core)
    assert not set(core) & set(HARNESS_MODULES), sorted(core)
    venv, env = _venv(tmp_path, wheel, (), env)
    proj = tmp_path / "my_spacecraft"
    proj.mkdir()
    for module in HARNESS_MODULES:  # the venv sees only the core, whatever the running environment holds
        res = _run(["python", "-c", f"import {module}"], proj, env, status=1)
        assert "ModuleNotFoundError" in res.stderr
    _run(["apogen", "init"], proj, env)
    (proj / "generated").mkdir()
    # the committed measurement record: an input of the generation (apogen.measured)
    (proj / "generated" / "measured.json").write_bytes((clone / "generated" / "measured.json").read_bytes())
    res = _run(["apogen", "generate"], proj, env)
    assert "deriving" in res.stderr  # cold: timestamped stage lines, not a terminal
    committed, out = clone / "generated", proj / "generated"
    assert sorted(p.name for p in committed.iterdir()) == sorted(p.name for p in out.iterdir())
    for p in committed.iterdir():
        assert (out / p.name).read_bytes() == p.read_bytes(), p.name
    _run(["apogen", "generate", "--check"], proj, env, timeout=120)
    res = _run(["apogen", "list", "--only", "cwh"], proj, env, timeout=120)
    assert "apo_cwh_stm" in res.stdout
    for cmd in (["simulate", "apf"], ["validate", "--cases", "2"], ["report", "lq"], ["bench"]):
        res = _run(["apogen", *cmd], proj, env, timeout=120, status=2)
        assert res.stderr.count("\n") == 1 and res.stderr.startswith(
            f"apogen: {cmd[0]} needs the harness extra: pip install 'apogen[harness]' (missing module "), res.stderr
        assert res.stdout == ""


@slow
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
    (proj / "generated" / "measured.json").write_bytes((clone / "generated" / "measured.json").read_bytes())
    _run(["apogen", "generate"], proj, env)
    out = proj / "generated"
    assert (out / "my_notes.txt").read_text() == "the user's\n"
    committed = clone / "generated"
    assert sorted(p.name for p in committed.iterdir()) == sorted(p.name for p in out.iterdir() if p.name != "my_notes.txt")
    for p in committed.iterdir():
        assert (out / p.name).read_bytes() == p.read_bytes(), p.name
    assert (GENERATED / "manifest.json").read_bytes() == (out / "manifest.json").read_bytes()
    _run(["apogen", "generate", "--check"], proj, env, timeout=120)
    # the harness commands, briefly, on the project's generated/
    res = _run(["apogen", "validate", "--precision", "double", "--cases", "2", "--quiet"], proj, env)
    assert "within target" in res.stdout
    res = _run(["apogen", "simulate", "final_approach", "--t-end", "1", "--quiet", "--ideal", "--out", "sim"], proj, env)
    assert (proj / "sim").is_dir()
    res = _run(["apogen", "bench", "--suite", "kernels", "--calls", "2000", "--only", "cwh_stm", "--quiet"], proj, env)
    assert "cwh_stm" in res.stdout
    assert _site_files(venv) == before, "something was written into site-packages"


# -- the default tier ------------------------------------------------------------------------------

def _raises(exc):
    def command(args):
        raise exc
    return command


def test_a_harness_command_without_its_extra_says_in_one_line_what_to_install(monkeypatch, capsys):
    monkeypatch.setattr(cli, "cmd_simulate", _raises(ModuleNotFoundError("No module named 'scipy'", name="scipy")))
    assert cli.main(["simulate", "apf"]) == 2
    out, err = capsys.readouterr()
    assert (out, err) == ("", "apogen: simulate needs the harness extra: pip install 'apogen[harness]' "
                              "(missing module scipy)\n")


@pytest.mark.parametrize("argv", [["simulate", "apf"], ["report", "ocp", "--quick"], ["validate"],
                                  ["bench", "--suite", "lq"], ["campaign", "apf", "--samples", "1", "--out", "x"]])
def test_a_missing_extra_is_found_before_any_work(monkeypatch, capsys, argv):
    """The modules of the extra are looked up before the command starts: nothing runs."""
    monkeypatch.setattr(cli, "_find_spec", lambda name: None if name == "casadi" else object())
    monkeypatch.setattr(cli, f"cmd_{argv[0]}", _raises(AssertionError("the command ran")))
    assert cli.main(argv) == 2
    out, err = capsys.readouterr()
    assert (out, err) == ("", f"apogen: {argv[0]} needs the harness extra: pip install 'apogen[harness]' "
                              "(missing module casadi)\n")


def test_the_generator_bench_and_fuzz_need_no_extra():
    parse = cli.parser().parse_args
    assert not cli._needs_extra(parse(["bench", "--suite", "generator"]))
    assert not cli._needs_extra(parse(["fuzz"]))
    assert cli._needs_extra(parse(["bench"]))


@pytest.mark.parametrize("command, missing", [
    ("simulate", "apogen.harness.sim.plant"),  # apogen's own module: a bug, not an install
    ("simulate", "yaml"),                      # no module of the extra
    ("list", "scipy"),                         # the core needs no module of the extra
])
def test_any_other_missing_module_stays_a_traceback(monkeypatch, command, missing):
    monkeypatch.setattr(cli, f"cmd_{command}", _raises(ModuleNotFoundError(f"No module named {missing!r}", name=missing)))
    with pytest.raises(ModuleNotFoundError):
        cli.main([command, *(["apf"] if command == "simulate" else [])])


def test_check_names_a_derivation_input_of_another_version(tmp_path, monkeypatch, capsys):
    from apogen import emit

    out = tmp_path / "gen"
    res = run_cli("generate", "--only", "cwh", "--quiet", "--out", str(out))
    assert res.returncode == 0, res.stderr
    made = json.loads((out / "manifest.json").read_text())["derivation_inputs"]
    assert made == {n: metadata.version(n) for n in ("sympy", "mpmath", "numpy", "jinja2")}
    check = ["generate", "--check", "--only", "cwh", "--quiet", "--out", str(out)]
    assert cli.main(check) == 0
    with monkeypatch.context() as m:  # this sympy is another one
        m.setattr(emit, "derivation_inputs", lambda: dict(made, sympy="1.13.3"))
        capsys.readouterr()
        assert cli.main(check) == 1
        lines = capsys.readouterr().err.splitlines()
    assert lines[0].startswith("apogen: ") and "is stale" in lines[0], lines
    assert lines[1] == (f"  it was generated with sympy {made['sympy']}; this is sympy 1.13.3 (to reproduce it: "
                        f"pip install 'sympy=={made['sympy']}'; constraints.txt in a source checkout pins those of "
                        "its committed generated/)"), lines
    (out / "apo_cwh.h").write_text("/* edited */\n")  # stale with the same versions: no word of them
    assert cli.main(check) == 1
    assert "generated with" not in capsys.readouterr().err


def test_the_constraints_pin_the_derivation_inputs_of_the_committed_tree():
    pins = dict(re.fullmatch(r"([a-z0-9_.-]+)==(\S+)", line).groups()
                for line in (ROOT / "constraints.txt").read_text().splitlines() if line and not line.startswith("#"))
    recorded = json.loads((GENERATED / "manifest.json").read_text())["derivation_inputs"]
    assert pins == recorded
