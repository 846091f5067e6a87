"""The generated C as a flight build sees it: strict compilers, the fragments, the manifest."""
import json
import re
import shutil
import subprocess

import pytest

from conftest import GENERATED, ROOT
from apogen.harness.build.library import STRICT_FLAGS, compile_strict, compilers

REQUIRED = {
    "apo_cwh_stm": "int apo_cwh_stm(double n, double t, double phi[36]);",
    "apo_ell_stm": "int apo_ell_stm(double e, double theta0, double theta, double phi[36]);",
    "apo_saa_stm": "int apo_saa_stm(double t, double phi[36]);",
    "apo_cwh_tpbvp": "int apo_cwh_tpbvp(double n, double T, const double r0[3], const double v0[3], "
                     "const double rf[3], double dv_i[3], double dv_f[3]);",
    "apo_cwh_aapf_init": "int apo_cwh_aapf_init(apo_cwh_aapf_state *state, double n, double T, const double theta0[6]);",
    "apo_cwh_aapf_step": "int apo_cwh_aapf_step(apo_cwh_aapf_state *state, double dt, const double r[3], "
                         "const double v[3], const double rf[3], const double vf[3], const double obs[42], "
                         "const double obs_v[42], double dv[3]);",
    "apo_saa_apf_step": "int apo_saa_apf_step(apo_saa_apf_state *state, double dt, const double alpha[3], "
                        "const double rate[3], const double alphaf[3], const double ratef[3], const double P[9], "
                        "double dw[3], double tau[3]);",
}


@pytest.mark.parametrize("compiler", compilers())
@pytest.mark.parametrize("opt", [pytest.param("-O0", marks=pytest.mark.slow), "-O2"])
@pytest.mark.parametrize("precision", ["double", pytest.param("float", marks=pytest.mark.slow)])
def test_strict_flags_compile_both_precisions(tmp_path, request, precision, compiler, opt):
    d = GENERATED if precision == "double" else request.getfixturevalue("float_dir")
    compile_strict(d, tmp_path / d.name / compiler, compiler=compiler, opt=opt)


def test_required_signatures_and_manifest_fields():
    man = json.loads((GENERATED / "manifest.json").read_text())
    by_name = {f["name"]: f for f in man["functions"]}
    for name, sig in REQUIRED.items():
        assert by_name[name]["c_signature"] == sig
        header = (GENERATED / by_name[name]["header"]).read_text()
        assert sig in header
    for f in man["functions"]:
        assert set(f["ops"]) == {"add", "mul", "div", "sqrt", "trig", "other"}
        assert f["equations"] and f["precision"] == "double"
        for a in f["arguments"]:
            assert a["units"] and a["role"] and a["doc"] and isinstance(a["shape"], list)
        reads = [a for a in f["arguments"] if a["direction"] == "in"] or f.get("state", {}).get("reads")
        assert ("APO_ERR_NONFINITE" in f["returns"]["statuses"]) == bool(reads), f["name"]
    # every state struct is declared in its family header, every member with units
    for tname, t in man["types"].items():
        assert t["c_declaration"] in (GENERATED / t["header"]).read_text()
        assert all(m["units"] and m["doc"] for m in t["members"])
    for f in man["functions"]:
        if "state" in f:
            assert f["state"]["c_type"] in man["types"] and f["c_signature"].startswith(
                f"int {f['name']}({f['state']['c_type']} *state")
    saa = by_name["apo_saa_stm"]["generation_parameters"]
    assert saa["inertia"] == [[300.0, 20.0, 10.0], [20.0, 110.0, 0.0], [10.0, 0.0, 200.0]]
    assert by_name["apo_cwh_tpbvp"]["generation_parameters"]["singular_tol"] == 1e-6  # Config().singular_tol


def test_flight_rules_in_the_sources():
    for src in GENERATED.glob("*.c"):
        text = re.sub(r"/\*.*?\*/", "", src.read_text(), flags=re.S)
        assert "malloc" not in text and "static double" not in text.replace("static void", "")
        # every loop runs a fixed number of times: its bound is a literal or the helper's size n
        for m in re.finditer(r"\bfor\s*\(([^;]*);([^;]*);", text):
            assert re.fullmatch(r"\s*\w+ (<|>=) (\d+|n)\s*", m.group(2)), m.group(0)
        assert not re.search(r"\bwhile\b|\bgoto\b", text)
        includes = set(re.findall(r"#include [<\"]([^>\"]+)[>\"]", text))
        own = {"math.h", f"apo_{src.stem[4:]}.h"}
        if src.name == "apo_selftest.c":  # the self-test calls the functions of every family
            own |= {p.name for p in GENERATED.glob("apo_*.h")}
        assert includes <= own
        # every function returns a status; the file-local solvers are the only other functions
        for m in re.finditer(r"^(\w[\w ]*?) (apo_\w+)\(", text, flags=re.M):
            if m.group(2).startswith("apo_gauss_solve"):
                assert m.group(1) == "static int", m.group(0)
            elif m.group(2).startswith("apo_gauss_elim"):  # certified solves: no status to return
                assert m.group(1) == "static void", m.group(0)
            else:
                assert m.group(1) == "int", m.group(0)


@pytest.mark.slow  # a whole build through make: the slow tier
def test_example_builds_through_the_make_fragment_and_runs(tmp_path):
    res = subprocess.run(["make", "-s", "-C", str(ROOT / "examples"), f"OBJDIR={tmp_path}", "demo"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    out = subprocess.run([str(tmp_path / "demo")], capture_output=True, text=True, check=True).stdout
    lines = out.splitlines()
    assert lines[0].startswith("T=600.0 status=0")
    assert "T=3141.6 status=3" in lines[2] and "dv_i=[0.000000 0.000000 0.000000]" in lines[2]
    assert "SAA T=20 status=0" in lines[4]
    assert not list(GENERATED.glob("*.o"))
    # the pure-C closed loop of Table 6-1 equals the harness's (Python loop, cffi, scipy STM)
    import numpy as np

    from apogen.harness.campaign.runner import OBSTACLES_14
    from apogen.harness.sim.closed_loop import Scenario, scenario_stm, simulate
    from apogen.harness.build.laws import make_law

    m = re.fullmatch(r"AAPF Table 6-1 settle=(\S+) effort=(\S+)", lines[5])
    sc = Scenario("cwh", "aapf", [750.0, 0.0, -500.0], [0.5, 2.0, 0.0], dt=1.0, t_max=8000.0, n=0.0012, T=1000.0,
                  theta0=0.002 * np.array([1, 0, 0, 1, 0, 1.0]), obstacles=OBSTACLES_14, stop_at_settle=True)
    res = simulate(lambda model, method: make_law(model, method), sc, scenario_stm(sc))
    assert res.settle_time == float(m.group(1)) > 0
    assert abs(res.cost_at_settle - float(m.group(2))) <= 1e-5


@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake not installed")
@pytest.mark.slow  # a whole build through cmake: the slow tier
def test_example_builds_through_the_cmake_fragment(tmp_path):
    b = tmp_path / "build"
    r = subprocess.run(["cmake", "-S", str(ROOT / "examples"), "-B", str(b), "-DCMAKE_BUILD_TYPE=Release"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run(["cmake", "--build", str(b)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    out = subprocess.run([str(b / "demo")], capture_output=True, text=True, check=True).stdout
    assert out.splitlines()[0].startswith("T=600.0 status=0")


def test_strict_flags_are_the_flight_flags():
    assert STRICT_FLAGS == ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion",
                            "-Wdouble-promotion", "-Wshadow"]
