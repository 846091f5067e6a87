"""The sanitizer fuzz driver: the committed tree keeps its status contract on random inputs, and
the driver catches a function that breaks it."""
import json
import shutil

import pytest

from conftest import GENERATED, run_cli

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")

from apogen.harness.check import fuzz  # noqa: E402


@pytest.mark.slow  # 2000 sanitized calls per function: the slow tier
def test_the_committed_tree_keeps_its_contract():
    calls = 2000
    rep = fuzz.run(GENERATED, calls, seed=7)
    man = json.loads((GENERATED / "manifest.json").read_text())
    assert [f.name for f in rep.functions] == [f["name"] for f in man["functions"]]
    for f in rep.functions:
        assert f.calls == calls and sum(f.statuses.values()) == calls, f
        assert set(f.statuses) <= set(f.listed), f
    assert rep.n_violations == 0, fuzz.summary(rep)
    # the draws reach past the input checks: every function succeeds on some calls
    assert all(f.statuses.get("APO_OK") for f in rep.functions), fuzz.table(rep)


STATUSES = {"APO_OK": {"value": 0, "doc": ""}, "APO_ERR_NONFINITE": {"value": 1, "doc": ""},
            "APO_ERR_DOMAIN": {"value": 2, "doc": ""}}

FAKE_H = """#include "apo_status.h"
typedef struct { double acc; double k[2]; } apo_fake_state;
int apo_fake_good(double x, double y[2]);
int apo_fake_nan(double x, double y[2]);
int apo_fake_unlisted(double x, double y[2]);
int apo_fake_dirty(double x, double y[2]);
int apo_fake_scribble(const double a[2], double y[1]);
int apo_fake_init(apo_fake_state *state, double a);
int apo_fake_step(apo_fake_state *state, double x, double y[1]);
"""

FAKE_C = """#include <math.h>
#include "apo_fake.h"
int apo_fake_good(double x, double y[2])
{
    if (!isfinite(x)) { y[0] = 0.0; y[1] = 0.0; return APO_ERR_NONFINITE; }
    y[0] = x; y[1] = 0.5 * x;
    return APO_OK;
}
/* returns 0 with a NaN output for negative x */
int apo_fake_nan(double x, double y[2])
{
    if (!isfinite(x)) { y[0] = 0.0; y[1] = 0.0; return APO_ERR_NONFINITE; }
    y[0] = sqrt(x); y[1] = x;
    return APO_OK;
}
/* returns a status it does not list */
int apo_fake_unlisted(double x, double y[2])
{
    if (!isfinite(x)) { y[0] = 0.0; y[1] = 0.0; return APO_ERR_NONFINITE; }
    if (x > 10.0) { y[0] = 0.0; y[1] = 0.0; return APO_ERR_DOMAIN; }
    y[0] = x; y[1] = x;
    return APO_OK;
}
/* fails without zeroing its outputs */
int apo_fake_dirty(double x, double y[2])
{
    if (!isfinite(x)) { y[0] = 0.0; return APO_ERR_NONFINITE; }
    y[0] = x; y[1] = x;
    return APO_OK;
}
/* writes into its (const) input */
int apo_fake_scribble(const double a[2], double y[1])
{
    if (!(isfinite(a[0]) && isfinite(a[1]))) { y[0] = 0.0; return APO_ERR_NONFINITE; }
    ((double *)a)[1] = 0.0;
    y[0] = a[0];
    return APO_OK;
}
int apo_fake_init(apo_fake_state *state, double a)
{
    if (!isfinite(a)) { return APO_ERR_NONFINITE; }
    state->acc = 0.0; state->k[0] = a; state->k[1] = 1.0;
    return APO_OK;
}
/* changes its state before it fails */
int apo_fake_step(apo_fake_state *state, double x, double y[1])
{
    state->acc += 1.0;
    if (!(isfinite(x) && isfinite(state->acc) && isfinite(state->k[0]) && isfinite(state->k[1]))) {
        y[0] = 0.0; return APO_ERR_NONFINITE;
    }
    y[0] = x;
    return APO_OK;
}
"""


def _arg(name, direction, shape=()):
    return {"name": name, "direction": direction, "c_type": "double" + (f"[{shape[0]}]" if shape else ""),
            "shape": list(shape), "role": "", "units": "", "doc": ""}


def _fn(name, args, statuses=("APO_OK", "APO_ERR_NONFINITE"), state=None):
    f = {"name": name, "family": "fake", "header": "apo_fake.h", "arguments": args,
         "returns": {"c_type": "int", "statuses": list(statuses)}, "ops": {"add": 1}}
    if state:
        f["state"] = state
    return f


@pytest.fixture
def fake_tree(tmp_path):
    d = tmp_path / "gen"
    d.mkdir()
    (d / "apo_status.h").write_text("".join(f"#define {k} {v['value']}\n" for k, v in STATUSES.items()))
    (d / "apo_fake.h").write_text(FAKE_H)
    (d / "apo_fake.c").write_text(FAKE_C)
    xy = [_arg("x", "in"), _arg("y", "out", (2,))]
    st = {"c_type": "apo_fake_state", "reads": True, "writes": ["acc"]}
    man = {"generator": "apogen (a hand-made tree)", "precision": "double", "statuses": STATUSES,
           "types": {"apo_fake_state": {"members": [
               {"name": "acc", "c_type": "double", "shape": []}, {"name": "k", "c_type": "double[2]", "shape": [2]}]}},
           "functions": [_fn("apo_fake_good", xy), _fn("apo_fake_nan", xy), _fn("apo_fake_unlisted", xy),
                         _fn("apo_fake_dirty", xy),
                         _fn("apo_fake_scribble", [_arg("a", "in", (2,)), _arg("y", "out", (1,))]),
                         _fn("apo_fake_init", [_arg("a", "in")], state={**st, "reads": False, "writes": ["acc", "k"]}),
                         _fn("apo_fake_step", [_arg("x", "in"), _arg("y", "out", (1,))], state=st)]}
    (d / "manifest.json").write_text(json.dumps(man))
    return d


def test_the_checker_catches_each_kind_of_violation(fake_tree):
    rep = fuzz.run(fake_tree, 3000, seed=3)
    v = {f.name: f.violations for f in rep.functions}
    assert v["apo_fake_good"] == {}
    assert set(v["apo_fake_nan"]) == {"nonfinite_output"}
    assert set(v["apo_fake_unlisted"]) == {"unlisted_status"}
    assert set(v["apo_fake_dirty"]) == {"nonzero_output"}
    assert set(v["apo_fake_scribble"]) == {"input_modified"}
    assert v["apo_fake_init"] == {}
    assert set(v["apo_fake_step"]) == {"state_changed"}
    assert rep.n_violations > 0 and rep.examples
    # what was not returned: a listed status nobody produced is reported
    good = next(f for f in rep.functions if f.name == "apo_fake_good")
    assert good.never == [] and good.statuses["APO_OK"] + good.statuses["APO_ERR_NONFINITE"] == 3000


def test_a_sanitizer_report_stops_the_run(fake_tree):
    c = fake_tree / "apo_fake.c"
    c.write_text(c.read_text().replace("y[0] = x; y[1] = 0.5 * x;", "y[0] = x; y[2] = 0.5 * x;"))
    with pytest.raises(fuzz.FuzzError, match="apo_fake_good.*\n(.|\n)*AddressSanitizer"):
        fuzz.run(fake_tree, 100)


def test_the_command_exits_nonzero_on_a_violation(fake_tree):
    res = run_cli("fuzz", "--gen", str(fake_tree), "--calls", "500", "--quiet")
    assert res.returncode == 1, res.stderr
    assert "apo_fake_nan" in res.stdout and "nonfinite_output" in res.stdout
    assert run_cli("fuzz", "--gen", str(fake_tree), "--precision", "float").returncode == 2
