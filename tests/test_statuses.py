"""Every status a function lists is reachable: for each one, an input that produces it.

For every function of the committed manifest this test finds, by rule, an input for each status
in its ``returns.statuses``: a nominal call (APO_OK); NaN and inf in each input (NONFINITE);
each bounded input just outside its envelope, and the envelope's conditions broken (DOMAIN);
a singular horizon found independently of the C, as a root of det Phi12 of the reference STM
(scipy expm of the model matrix, or the integrated elliptic STM), or by scanning the series'
time (SINGULAR); huge values in the inputs or a corrupted state that carry no bound (RESULT);
dt = 0 (PERIOD); the chaser on its goal (HANDOVER). On every failure all outputs must be zero
and a state read must be left unchanged. A status listed but never produced fails the test
(remove it from the function, or add its witness here); so does one produced but not listed.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from apogen.harness.check import reference as R

TWO_PI = 2 * math.pi
R0, V0, RF = [120.0, -80.0, 40.0], [0.1, -0.05, 0.02], [5.0, 2.0, -1.0]
A0, W0, AF = [0.1, -0.05, 0.08], [0.01, -0.02, 0.005], [0.0, 0.01, 0.0]


def _nominal(lib, name: str) -> list:
    """A call with status 0 (inputs only; a stateful function gets its state separately)."""
    f = lib.functions[name]
    fam = f.entry["family"]
    if name.endswith("_stm"):
        return {"cwh": [1e-3, 100.0], "ell": [0.1, 0.3, 1.0], "saa": [10.0]}[fam]
    if name.endswith(("_tpbvp", "_twoburn_cost")):
        return {"cwh": [1e-3, 1000.0, R0, V0, RF], "ell": [0.1, 0.3, 1.5, R0, V0, RF],
                "saa": [10.0, A0, W0, AF]}[fam]
    if name.endswith("_vprofile"):
        return {"cwh": [1e-3, 1000.0, R0, RF], "ell": [0.1, 0.3, 1.5, R0, RF], "saa": [10.0, A0, AF]}[fam]
    if name.startswith("lq_") and name.endswith("_gain"):
        return [0.5 * f.entry["envelope"]["inputs"]["tau"][1]]  # half the horizon tf
    if name.startswith("lq_two_dof"):
        return [19.5, 20.0]
    if name.startswith("lq_ell_final"):
        lo, hi = f.entry["envelope"]["inputs"]["theta"]
        return [0.5 * (lo + hi)]
    raise KeyError(name)


# -- the guidance laws (stateful) ---------------------------------------------------------------
OBS = np.array([[500.0, 0, 0], [-500, 0, 0], [0, 500, 0], [0, -500, 0], [0, 0, 500], [0, 0, -500],
                [300, 300, 0], [-300, 300, 0], [300, -300, 0], [-300, -300, 0], [0, 300, 300],
                [0, -300, 300], [0, 300, -300], [0, -300, -300]], float)


class Law:
    """A state made by the matching init, and a nominal step call."""

    def __init__(self, lib, name: str):
        self.lib, self.name = lib, name
        self.model, self.method = name.split("_")[:2]
        self.cwh = self.model == "cwh"
        self.init = lib.functions[f"{self.model}_{self.method}_init"]

    def init_args(self):
        wt = self.lib.functions["saa_stm"].entry["generation_parameters"]["omega_t"]
        if self.method == "apf":
            return [] if self.cwh else [wt]
        p = 1e-3 if self.cwh else wt
        T = 1000.0 if self.cwh else 10.0
        return [p, T, [1e-3, 0.0, 0.0, 1e-3, 0.0, 1e-3] if self.cwh else [1.0, 0.0, 0.0, 1.0, 0.0, 1.0]]

    def fresh(self):
        st = self.init.new_state()
        status, *_ = self.init(st, *self.init_args())
        assert status == 0, self.name
        return st

    def step_args(self, **over):
        f = self.lib.functions[self.name]
        ins = [a["name"] for a in f.entry["arguments"] if a["direction"] == "in"]
        far = [900.0, -400.0, 100.0] if self.cwh else [0.3, -0.2, 0.1]
        base = {"dt": 1.0, "r": far, "v": [0.0] * 3, "rf": [0.0] * 3, "vf": [0.0] * 3,
                "alpha": far, "rate": [0.0] * 3, "alphaf": [0.0] * 3, "ratef": [0.0] * 3,
                "obs": OBS * (1.0 if self.cwh else 1e-3), "obs_v": np.zeros_like(OBS),
                "P": np.eye(3) * (1e-6 if self.cwh else 1.0), "T": 1000.0 if self.cwh else 10.0}
        base.update(over)
        return [base[i] for i in ins]


def _snapshot(ffi, st) -> bytes:
    return bytes(ffi.buffer(st))


# -- the search ---------------------------------------------------------------------------------
_ROOTS: dict = {}


def _horizon_roots(lib, name: str) -> list:
    """Inputs at roots of det Phi12 of the reference STM, for the transfer kernels."""
    fam = lib.functions[name].entry["family"]
    args = _nominal(lib, name)
    key = (fam, lib.precision, len(args))
    if key not in _ROOTS:
        _ROOTS[key] = _roots(lib, name, fam, args)
    return [list(a) for a in _ROOTS[key]]


def _roots(lib, name, fam, args) -> list:
    out = []
    if fam == "cwh":
        n = args[0]
        f = lambda T: np.linalg.det(R.cwh_stm(n, T, "expm")[:3, 3:])  # noqa: E731
        grid = np.linspace(1.0, 5.5 * math.pi / n, 600)
    elif fam == "saa":
        gp = lib.functions["saa_stm"].entry["generation_parameters"]
        J, wt = np.array(gp["inertia"]), np.array(gp["omega_t"])
        f = lambda T: np.linalg.det(R.saa_stm(J, wt, T, "expm")[:3, 3:])  # noqa: E731
        hi = lib.functions[name].entry["envelope"]["inputs"]["T"][1]
        grid = np.linspace(0.5, hi, 600)
    else:
        e, th0 = args[0], args[1]
        f = lambda thf: np.linalg.det(R.ell_stm(e, th0, thf)[:3, 3:])  # noqa: E731
        grid = np.linspace(th0 + 0.5, th0 + 3 * TWO_PI, 120)
    vals = [f(x) for x in grid]
    for a, b, fa, fb in zip(grid, grid[1:], vals, vals[1:]):
        if fa == 0 or fa * fb < 0:
            root = brentq(f, a, b, xtol=1e-15, rtol=4 * np.finfo(float).eps)
            a2 = list(args)
            a2[{"cwh": 1, "saa": 0, "ell": 2}[fam]] = root
            out.append(a2)
        if len(out) >= 3:
            break
    return out


def _series_scan(lib, name: str) -> list:
    """Times before the end of the horizon, far and near (the series' U may be singular there)."""
    f = lib.functions[name]
    if "tau" in f.entry["envelope"]["inputs"]:
        return [[t] for t in np.concatenate([[0.0], np.geomspace(1e-6, 1e30, 3000)])]
    if "tf" in f.entry["envelope"]["inputs"]:
        return [[t, 20.0] for t in np.concatenate([20.0 - np.geomspace(1e-3, 1e6, 4000), 20.0 + np.geomspace(1e-3, 1e6 - 20.0, 400)])]
    lo, hi = f.entry["envelope"]["inputs"]["theta"]
    return [[x] for x in np.linspace(lo, hi, 3001)]


def _huge(lib, name: str) -> list:
    """Every unbounded input at a huge value (overflow beyond any envelope)."""
    f = lib.functions[name]
    ins = [a for a in f.entry["arguments"] if a["direction"] == "in"]
    out = []
    for v in [1e300, -1e300, 3e38] + list(np.geomspace(1e10, 1e300, 59)):
        args = []
        for a, nom in zip(ins, _nominal(lib, name)):
            args.append((np.full(int(np.prod(a["shape"])), v) if a["shape"] else v)
                        if f.entry["envelope"]["inputs"][a["name"]] is None else nom)
        out.append(args)
        out.append([(-x if isinstance(x, float) else x) for x in args[:1]] + args[1:])
    return out


def _outside(lib, name: str, nominal: list) -> list:
    """Each bounded input just beyond each end of its range, and the nominal with NaN and inf."""
    f = lib.functions[name]
    ins = [a for a in f.entry["arguments"] if a["direction"] == "in"]
    env = f.entry["envelope"]["inputs"]
    calls = []
    for i, a in enumerate(ins):
        for bad in ([math.nan, math.inf, -math.inf]
                    + ([math.nextafter(env[a["name"]][1], math.inf), math.nextafter(env[a["name"]][0], -math.inf),
                        2 * env[a["name"]][1] + 1.0] if env[a["name"]] is not None else [])):
            args = [np.array(x, float).copy() if np.ndim(x) else x for x in nominal]
            if np.ndim(args[i]):
                args[i].reshape(-1)[0] = bad
            else:
                args[i] = bad
            calls.append(args)
    return calls


def _conditions(lib, name: str, nominal: list) -> list:
    """The envelope's conditions on the inputs, broken (n T beyond three orbits, |n t| too large;
    an elliptic transfer's span beyond one revolution, zero or negative)."""
    f = lib.functions[name]
    if not f.entry["envelope"]["conditions"]:
        return []
    if f.entry["family"] == "ell":
        out = []
        for span in (2.0 * math.pi * (1 + 1e-12), 0.0, -0.5):
            a = list(nominal)
            a[2] = a[1] + span
            out.append(a)
        return out
    a = list(nominal)
    a[1] = (1e4 if name.endswith("_stm") else 6.0 * math.pi) / a[0] * (1 + 1e-12)
    return [a]


def _calls_plain(lib, name: str) -> list:
    nominal = _nominal(lib, name)
    calls = [nominal] + _outside(lib, name, nominal) + _conditions(lib, name, nominal)
    statuses = lib.functions[name].entry["returns"]["statuses"]
    if "APO_ERR_SINGULAR" in statuses:
        calls += _horizon_roots(lib, name) if not name.startswith("lq_") else _series_scan(lib, name)
    if "APO_ERR_RESULT" in statuses:
        calls += _huge(lib, name)
    return calls


def _plain(lib, name: str) -> dict:
    f = lib.functions[name]
    seen: dict[int, list] = {}
    for args in _calls_plain(lib, name):
        st, *outs = f(*args)
        if st != 0:
            assert all(not np.any(o) for o in outs), (name, st, "outputs not zeroed")
        seen.setdefault(st, args)
    return seen


def _stateful(lib, name: str) -> dict:
    law = Law(lib, name)
    f = lib.functions[name]
    seen: dict[int, list] = {}

    def call(st, args):
        before = _snapshot(lib.ffi, st)
        status, *outs = f(st, *args)
        if status != 0:
            assert all(not np.any(o) for o in outs), (name, status)
            assert _snapshot(lib.ffi, st) == before, (name, status, "state changed")
        seen.setdefault(status, args)

    if name.endswith("_init"):
        args = law.init_args()
        call(f.new_state(), args)
        for i in range(len(args)):
            for bad in (math.nan, -1.0, 1e300):
                a = [np.array(x, float).copy() if np.ndim(x) else x for x in args]
                if np.ndim(a[i]):
                    a[i].reshape(-1)[0] = bad
                else:
                    a[i] = bad
                call(f.new_state(), a)
        if law.method == "aapf":  # a singular horizon: Phi12(T) of the law's model
            roots = _horizon_roots(lib, f"{law.model}_tpbvp")
            for r in roots:
                a = list(args)
                a[1] = r[1] if law.cwh else r[0]
                call(f.new_state(), a)
        return seen
    if name.endswith("_horizon"):
        st = law.fresh()
        for T in [1000.0 if law.cwh else 10.0, math.nan, -1.0, 0.0, 1e300]:
            call(st, [T])
        for r in _horizon_roots(lib, f"{law.model}_tpbvp"):
            call(st, [r[1] if law.cwh else r[0]])
        _corrupted(lib, law, f, lambda s: call(s, [1000.0 if law.cwh else 10.0]))
        return seen
    # a step: nominal, NaN, the period, P's domain, the goal, and a corrupted state
    call(law.fresh(), law.step_args())
    call(law.fresh(), law.step_args(rf=[math.nan, 0.0, 0.0], alphaf=[math.nan, 0.0, 0.0]))
    call(law.fresh(), law.step_args(dt=0.0))
    call(law.fresh(), law.step_args(P=-np.eye(3)))
    call(law.fresh(), law.step_args(r=[0.0] * 3, alpha=[0.0] * 3))
    call(law.fresh(), law.step_args(P=1e300 * np.eye(3), r=[1e10, 0, 0], alpha=[1e10, 0, 0]))
    for big in (1e100, 1e160, 1e200, 1e300):  # the step's inputs carry no bound: overflow
        call(law.fresh(), law.step_args(r=[big, 0, 0], alpha=[big, 0, 0], v=[big, 0, 0], rate=[big, 0, 0]))
    _corrupted(lib, law, f, lambda st: call(st, law.step_args()))
    # found by `apogen fuzz`: out of the goal's plane (r_z = 0) a huge rho33 gives 0 * inf
    _corrupted(lib, law, f, lambda st: call(st, law.step_args(r=[0.58, -371.4, 0.0])))
    return seen


def _corrupted(lib, law, f, call):
    """The call on states with one member at a time made huge (a state the C cannot bound)."""
    members = lib.manifest["types"][f.entry["state"]["c_type"]]["members"]
    for m in members:
        size = int(np.prod(m["shape"])) if m["shape"] else 1
        for v in (1e300, -1e300, 1.7976931348623157e308, -1.7976931348623157e308, 1e150):
            for which in ([list(range(size))] + [[i] for i in range(size)] if m["shape"] else [None]):
                st = law.fresh()
                if which is None:
                    setattr(st, m["name"], v)
                else:
                    arr = getattr(st, m["name"])
                    for i in which:
                        arr[i] = v
                call(st)


def _reached(lib, name: str) -> dict:
    return _stateful(lib, name) if "state" in lib.functions[name].entry else _plain(lib, name)


def _names(manifest_path):
    import json

    return [f["name"].removeprefix("apo_") for f in json.loads(manifest_path.read_text())["functions"]]


from conftest import GENERATED  # noqa: E402


def _params(manifest_path):
    """The functions whose singular horizons are searched with an integrated or slow reference
    (elliptic and SAA transfers, the SAA AAPF gains) run in the slow tier."""
    out = []
    for name in _names(manifest_path):
        slow = name.startswith(("ell_", "saa_")) and name.endswith(("_tpbvp", "_twoburn_cost", "_vprofile")) \
            or name in ("saa_aapf_init", "saa_aapf_horizon")
        out.append(pytest.param(name, marks=pytest.mark.slow) if slow else name)
    return out


@pytest.mark.parametrize("name", _params(GENERATED / "manifest.json"))
def test_every_listed_status_has_an_input(lib, name):
    listed = {lib.status[s] for s in lib.functions[name].entry["returns"]["statuses"]}
    seen = _reached(lib, name)
    code = {v: k for k, v in lib.status.items()}
    assert {code[s] for s in seen} == {code[s] for s in listed}, {code[s]: seen[s] for s in seen}
