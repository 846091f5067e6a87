"""The self-test that ships with the generated code (apo_selftest.h, apo_selftest.c).

Built with the strict flags and a five-line main that returns apo_selftest()'s count of failed
checks: 0 on the host for the committed double tree and for a float tree (gcc, and the self-test
compiled by clang), 0 under qemu-arm (cross-compiled, static, hard float) where the toolchain is
installed, and nonzero once an error of 1e-6 is planted in one kernel.
"""
import json
import re
import shutil
import subprocess

import pytest

from conftest import GENERATED

STRICT = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion", "-Wdouble-promotion",
          "-Wshadow"]
MAIN = """#include "apo_selftest.h"

int main(void)
{
    const int failed = apo_selftest();
    return (failed > 255) ? 255 : failed;
}
"""


def _tree(request, precision):
    return GENERATED if precision == "double" else request.getfixturevalue("float_dir")


def _compile(cc, src, obj, gen_dir):
    res = subprocess.run([cc, *STRICT, f"-I{gen_dir}", "-c", str(src), "-o", str(obj)], capture_output=True, text=True)
    assert res.returncode == 0 and not res.stderr.strip(), res.stderr


@pytest.fixture(scope="module")
def host_objects(tmp_path_factory):
    """gen_dir -> {file stem: object} compiled by gcc with the strict flags (once per tree)."""
    built = {}

    def get(gen_dir):
        key = str(gen_dir)
        if key not in built:
            out = tmp_path_factory.mktemp("obj")
            (out / "main.c").write_text(MAIN)
            objs = {}
            for src in sorted(gen_dir.glob("apo_*.c")) + [out / "main.c"]:
                objs[src.stem] = out / f"{src.stem}.o"
                _compile("gcc", src, objs[src.stem], gen_dir)
            built[key] = objs
        return built[key]
    return get


def _run(objs, exe):
    res = subprocess.run(["gcc", *[str(o) for o in objs], "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return subprocess.run([str(exe)], capture_output=True, text=True, timeout=120).returncode


def _manifest(gen_dir):
    return json.loads((gen_dir / "manifest.json").read_text())


def _checks(gen_dir) -> int:
    return _manifest(gen_dir)["selftest"]["checks"]


def test_every_function_has_vectors_and_its_simple_statuses():
    """Each function of the manifest has points with status 0 and one vector for each listed
    status that NaN, a range (where the function has one) or dt = 0 produce."""
    man = _manifest(GENERATED)
    st = man["selftest"]
    assert "apo_selftest.h" in man["files"] and "apo_selftest.c" in man["files"]
    assert st["checks"] == sum(sum(v.values()) for v in st["vectors"].values())
    text = (GENERATED / "apo_selftest.c").read_text()
    assert st["checks"] == sum(int(n) for n in re.findall(r"static const int expected\[(\d+)\]", text))
    for f in man["functions"]:
        got = st["vectors"].get(f["name"], {})
        assert got.get("APO_OK", 0) >= 2, (f["name"], got)
        listed = set(f["returns"]["statuses"])
        bounded = any(b is not None for b in f["envelope"]["inputs"].values())
        for s in ("APO_ERR_NONFINITE", "APO_ERR_PERIOD") + (("APO_ERR_DOMAIN",) if bounded else ()):
            if s in listed:
                assert got.get(s) == 1, (f["name"], s, got)
        assert set(got) <= listed, (f["name"], got)


@pytest.mark.parametrize("precision", ["double", pytest.param("float", marks=pytest.mark.slow)])
def test_the_self_test_passes_on_the_host(precision, request, host_objects, tmp_path):
    gen_dir = _tree(request, precision)
    objs = host_objects(gen_dir)
    assert _checks(gen_dir) > 300
    assert _run(objs.values(), tmp_path / "selftest") == 0


@pytest.mark.slow  # qemu and a second compiler: the slow tier
@pytest.mark.parametrize("precision", ["double", "float"])
def test_the_self_test_compiled_by_clang_passes(precision, request, host_objects, tmp_path):
    if shutil.which("clang") is None:
        pytest.skip("clang is not installed")
    gen_dir = _tree(request, precision)
    objs = dict(host_objects(gen_dir))
    objs["apo_selftest"] = tmp_path / "apo_selftest.o"
    _compile("clang", gen_dir / "apo_selftest.c", objs["apo_selftest"], gen_dir)
    assert _run(objs.values(), tmp_path / "selftest") == 0


@pytest.mark.slow  # qemu and a second compiler: the slow tier
@pytest.mark.parametrize("precision", ["double", "float"])
def test_the_self_test_passes_under_qemu_arm(precision, request, tmp_path):
    from apogen.harness.flight import qemu

    missing = qemu.missing_run_tools("qemu-arm")
    if missing:
        pytest.skip(f"missing {', '.join(missing)}")
    gen_dir = _tree(request, precision)
    (tmp_path / "main.c").write_text(MAIN)
    res = qemu.build_and_run([tmp_path / "main.c", *sorted(gen_dir.glob("apo_*.c"))], include_dirs=[gen_dir],
                             flags=STRICT, target="qemu-arm", work_dir=tmp_path / "arm", timeout=200)
    assert res.returncode == 0, (res.build_command, res.stderr)


@pytest.mark.slow  # the default tier's budget: a longer flight, report or build
def test_a_planted_error_is_caught(host_objects, tmp_path):
    """The first literal of apo_cwh_stm's outputs off by a relative 1e-6: some of its checks fail
    (those where that entry is not negligible in max|phi|), no other."""
    objs = dict(host_objects(GENERATED))
    tree = tmp_path / "gen"
    shutil.copytree(GENERATED, tree)
    src = (tree / "apo_cwh.c").read_text()
    start = src.index("int apo_cwh_stm(")
    end = src.index("\n}\n", start)
    lines = src[start:end].split("\n")
    for i, line in enumerate(lines):
        lit = next((m for m in re.finditer(r"(?<![\w.])\d+\.\d+(e[-+]?\d+)?", line)
                    if float(m.group(0)) not in (0.0, 1.0)), None)
        if re.match(r"\s*phi\[\d+\] = ", line) and lit is not None:
            lines[i] = line[:lit.start()] + repr(float(lit.group(0)) * (1 + 1e-6)) + line[lit.end():]
            break
    else:
        raise AssertionError("no literal in the outputs of apo_cwh_stm")
    (tree / "apo_cwh.c").write_text(src[:start] + "\n".join(lines) + src[end:])
    objs["apo_cwh"] = tmp_path / "apo_cwh.o"
    _compile("gcc", tree / "apo_cwh.c", objs["apo_cwh"], tree)
    failed = _run(objs.values(), tmp_path / "selftest")
    assert 1 <= failed <= _manifest(GENERATED)["selftest"]["vectors"]["apo_cwh_stm"]["APO_OK"], failed
