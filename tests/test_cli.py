"""The command line as a user meets it: a project folder with apogen.toml, usage errors (one line,
exit 2, no traceback), help texts, machine-readable output and progress off a terminal."""
import argparse
import json
import re
import shutil
import subprocess
import sys
import tomllib

import pytest

from conftest import GENERATED, ROOT, run_cli


def _one_line_error(res, *words):
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    assert "Traceback" not in res.stderr
    msg = [x for x in res.stderr.splitlines() if x.startswith("apogen:")]
    assert len(msg) == 1, res.stderr
    for w in words:
        assert w in msg[0], res.stderr
    return msg[0]


def test_python_m_apogen_prints_the_version():
    res = subprocess.run([sys.executable, "-m", "apogen", "--version"], capture_output=True, text=True, cwd="/")
    assert res.returncode == 0 and re.fullmatch(r"apogen \d+\.\d+\.\d+\n", res.stdout)


def test_every_subcommand_has_a_description_and_every_option_a_help_text():
    from apogen.cli import parser

    p = parser()
    subs = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    assert set(subs.choices) == {"init", "generate", "list", "validate", "bench", "report", "simulate", "fuzz", "campaign"}
    for name, sp in subs.choices.items():
        assert sp.description and len(sp.description) > 30, name
        for a in sp._actions:
            if isinstance(a, argparse._HelpAction):
                continue
            assert a.help and len(a.help) > 8, f"apogen {name} {a.option_strings or a.dest}: no help"


def test_init_writes_every_default_and_never_overwrites(tmp_path):
    from apogen import project
    from apogen.config import Config

    res = run_cli("init", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    text = (tmp_path / "apogen.toml").read_text()
    data = tomllib.loads(text)
    assert data["out"] == "generated"
    assert project.load(cwd=tmp_path).config == Config()  # every value is the default
    # every configurable key is spelled out (singular_tol, whose default depends on the
    # precision, as a comment)
    for key in ("inertia", "omega_t", "singular_tol", "pi_order", "cheb_degree", "theta_min", "rank_tol"):
        assert key in text
    assert "[lq.rendezvous]" in text and "[guidance.saa]" in text
    (tmp_path / "apogen.toml").write_text("# mine\n")
    _one_line_error(run_cli("init", cwd=tmp_path), "exists")
    assert (tmp_path / "apogen.toml").read_text() == "# mine\n"


def test_generate_finds_apogen_toml_and_writes_beside_it(tmp_path, fresh_tree):
    # a project folder away from the checkout; the derivations come from this run's cache
    (tmp_path / "apogen.toml").write_text('out = "fsw/guidance"\nprecision = "double"\n')
    (tmp_path / "fsw" / "guidance").mkdir(parents=True)
    (tmp_path / "fsw" / "guidance" / "Makefile.local").write_text("# the user's\n")
    # the committed measurement record: an input of the generation (apogen.measured)
    (tmp_path / "fsw" / "guidance" / "measured.json").write_bytes((GENERATED / "measured.json").read_bytes())
    res = run_cli("generate", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    out = tmp_path / "fsw" / "guidance"
    assert (out / "Makefile.local").read_text() == "# the user's\n"
    for p in GENERATED.iterdir():
        assert (out / p.name).read_bytes() == p.read_bytes(), p.name
    assert run_cli("generate", "--check", "--quiet", cwd=tmp_path).returncode == 0


def test_progress_off_a_terminal_is_timestamped_stage_lines(fresh_tree):
    res = run_cli("list", "--only", "cwh")  # stderr is a pipe here
    assert res.returncode == 0
    assert re.search(r"^\[\d{4}-\d\d-\d\d \d\d:\d\d:\d\d\] derivation cache: 1 of 1 registry entries$",
                     res.stderr, re.M), res.stderr


def test_list_json_is_machine_readable(fresh_tree):
    res = run_cli("list", "--json", "--quiet")
    assert res.returncode == 0, res.stderr
    funcs = json.loads(res.stdout)
    man = json.loads((GENERATED / "manifest.json").read_text())
    assert [f["name"] for f in funcs] == [f["name"] for f in man["functions"]]
    assert all(f["ops"] == m["ops"] and f["signature"] + ";" == m["c_signature"]
               for f, m in zip(funcs, man["functions"]))


@pytest.mark.parametrize("args,words", [
    (["simulate", "nosuch"], ["invalid choice", "nosuch"]),
    (["simulate", "apf", "--dt", "-1"], ["--dt", "positive"]),
    (["simulate", "apf", "--t-end", "0"], ["--t-end", "positive"]),
    (["generate", "--precision", "half"], ["--precision"]),
    (["generate", "--jobs", "0"], ["--jobs"]),
    (["validate", "--gen", "missing/"], ["--gen missing/", "no generated tree"]),
    (["report", "lq", "--gen", "missing/"], ["--gen missing/"]),
    (["report", "ocp", "--json", "."], ["--json .", "folder"]),
    (["bench", "--gen", "missing/"], ["--gen missing/"]),
    (["generate", "--config", "nosuch.toml"], ["--config nosuch.toml", "no such file"]),
    (["list", "--only", "cwh,nosuch"], ["nosuch", "unknown registry entry"]),
    (["frobnicate"], ["invalid choice"]),
    ([], ["required"]),
])
def test_usage_errors_are_one_line_with_exit_2(args, words, tmp_path):
    _one_line_error(run_cli(*args, cwd=tmp_path), *words)


def test_out_that_is_a_file_or_unwritable_is_refused_before_any_derivation(tmp_path):
    f = tmp_path / "generated"
    f.write_text("not a folder\n")
    # --no-cache: a derivation would take many seconds and print stage lines; the refusal comes first
    res = run_cli("generate", "--no-cache", "--out", str(f), cwd=tmp_path)
    _one_line_error(res, str(f), "existing file")
    assert "deriv" not in res.stderr
    assert f.read_text() == "not a folder\n" and sorted(p.name for p in tmp_path.iterdir()) == ["generated"]
    res = run_cli("generate", "--no-cache", "--out", "/proc/apogen-out")
    _one_line_error(res, "/proc/apogen-out", "not writable")
    assert "deriv" not in res.stderr


def test_a_user_file_with_a_generated_name_stops_generate_and_survives(tmp_path, fresh_tree):
    out = tmp_path / "gen"
    out.mkdir()
    (out / "README.md").write_text("# my flight software\n")
    _one_line_error(run_cli("generate", "--out", str(out)), "README.md", "not written by apogen")
    assert [p.name for p in out.iterdir()] == ["README.md"]
    assert (out / "README.md").read_text() == "# my flight software\n"


def test_validate_json_rows(tmp_path, monkeypatch):
    """``validate --json``: the rows as data (on a stand-in run: the sweep itself is tested in
    test_kernels)."""
    from apogen.cli import main
    from apogen.harness.check import validate as V

    rows = [V.Row("cwh_stm", "double", "default", 3, 2e-15, 1e-10), V.Row("ell_stm", "float", "default", 3, 1.0, 1e-5)]
    monkeypatch.setattr(V, "run", lambda *a, **k: rows)
    out = tmp_path / "v.json"
    assert main(["validate", "--gen", str(GENERATED), "--json", str(out), "--quiet"]) == 1
    data = json.loads(out.read_text())
    assert data["within_target"] == 1 and data["total"] == 2
    assert data["rows"][1] == {"function": "ell_stm", "precision": "float", "against": "default", "cases": 3,
                               "max_error": 1.0, "target": 1e-5, "ok": False}


@pytest.mark.parametrize("args,precisions,cases", [
    ([], ("double",), 30),  # the everyday check: the tree's own precision, fewer cases
    (["--full"], ("double", "float"), 60),
    (["--full", "--cases", "12"], ("double", "float"), 12),
    (["--precision", "float"], ("float",), 30),
])
def test_validate_is_an_everyday_check_and_full_is_the_complete_one(args, precisions, cases, monkeypatch):
    from apogen.cli import main
    from apogen.harness.check import validate as V

    seen = []
    monkeypatch.setattr(V, "run", lambda *a, **k: seen.append(a[:2]) or [V.Row("cwh_stm", "double", "default", 3,
                                                                                   0.0, 1e-10)])
    assert main(["validate", "--gen", str(GENERATED), "--quiet", *args]) == 0
    assert seen == [(precisions, cases)]


@pytest.mark.parametrize("remove,words", [
    (["apo_ell.c"], ["apo_ell.c missing"]),
    (["apo_saa.h", "apo_cwh.c"], ["apo_cwh.c, apo_saa.h missing"]),
])
def test_validate_on_an_incomplete_tree_is_one_line_before_any_work(tmp_path, remove, words):
    gen = tmp_path / "gen"
    shutil.copytree(GENERATED, gen)
    for name in remove:
        (gen / name).unlink()
    res = run_cli("validate", "--gen", str(gen))
    _one_line_error(res, f"--gen {gen}", "incomplete", *words)
    assert "validating" not in res.stderr and res.stdout == ""
    (gen / "manifest.json").write_text('{"functions": []}\n')  # not a generation's manifest
    _one_line_error(run_cli("bench", "--gen", str(gen)), f"--gen {gen}", "not the manifest of an apogen generation")


@pytest.mark.parametrize("args", [["list", "--json", "--only", "cwh"], ["--help"]])
def test_a_closed_stdout_ends_quietly(args):
    """``apogen list --json | head -1``: the reader is gone before apogen writes (a pipe whose
    read end is closed), so every write fails; apogen stops as a Unix tool does."""
    import os

    r, w = os.pipe()
    os.close(r)
    try:
        res = subprocess.run([sys.executable, "-m", "apogen", *args], stdout=w, stderr=subprocess.PIPE, text=True,
                             cwd=ROOT)
    finally:
        os.close(w)
    assert "Traceback" not in res.stderr and "BrokenPipe" not in res.stderr, res.stderr
    assert res.returncode in (0, 141), res.returncode
    assert args == ["--help"] or res.returncode == 141


def test_nothing_imports_the_command_line_but_the_entry_points():
    offenders = []
    for p in list((ROOT / "harness").rglob("*.py")) + list((ROOT / "derive").rglob("*.py")) + \
            [x for x in (ROOT / "apogen").glob("*.py") if x.name not in ("cli.py", "__main__.py")]:
        if re.search(r"^\s*(from apogen\.cli|from apogen import cli|import apogen\.cli)", p.read_text(), re.M):
            offenders.append(str(p.relative_to(ROOT)))
    assert offenders == []


def test_derive_knows_no_c_and_templates_do_no_mathematics():
    for p in (ROOT / "derive").glob("*.py"):
        text = p.read_text()
        assert not re.search(r"^\s*(from|import) (apogen\.(emit|printer|harness|cli)|jinja2|cffi)", text, re.M), p
    for p in (ROOT / "templates").glob("*.j2"):
        assert not re.search(r"\b(sympy|cos|sin|sqrt|exp)\s*\(", p.read_text()), p
