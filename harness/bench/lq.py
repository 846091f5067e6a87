"""``apogen bench --suite lq``: the generated Riccati kernels against integrating the DRE.

For every generated LQ kernel of the 2-DOF example (Table 7-1: A(t) = [[0, 1], [sin t, 0]],
B = [0; 1], Q = R = S_f = I, t_f = 20 s; Picard and homotopy series S^(k)(t), one function per
order) and of the CWH finite-horizon gains (``apo_lq_<instance>_gain(tau)``), one run prints:

1. ns per call of the generated C (gcc -O2), inputs cycled from a table of valid times, with the
   manifest op counts;
2. the alternatives that give the same S(t) at the same accuracy: (a) ``scipy.integrate.solve_ivp``
   of the differential Riccati equation from t_f back to t, timed in Python per evaluation, with
   the method and tolerance that reach the generated kernel's accuracy fastest; (b) fixed-step RK4
   of the DRE in C, in the benchmark's own driver program next to the generated functions, with
   the largest step that reaches the same accuracy;
3. the generator's time: the derivation (``derive.lq_kernels``) and the lowering to C
   (``apogen.emit.lower``) per system and kernel.

Accuracy is judged on the first ``CHECK`` entries of the input table (a stratified subset, see
:func:`time_table`) against a tight reference: S* of a DOP853 integration at rtol = atol = 1e-13
for the 2-DOF example, the exact propagation of the Hamiltonian in short steps of
``scipy.linalg.expm`` for the CWH instances. The generated S's own error against that reference is
the target the integrators must reach (not below ``MATCH_FLOOR``).
"""
from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from apogen.harness.bench.kernels import BUDGET_S, CFLAGS, REPEATS, TABLE, BenchError, _c, _gcc, _progress

ROOT = Path(__file__).resolve().parent.parent
GENERATED = ROOT / "generated"
FAMILIES = ("lq_two_dof", "lq_cwh")

#: check points: the first CHECK entries of the table (a stratified subset of it)
CHECK = 16
#: accuracy targets below this (relative) are raised to it: the generated CWH gains are at the
#: reference's own level (~1e-15), which double-precision integrations of the DRE reach, if at
#: all, only at many times their cost at 1e-13 (so the comparison is conservative there)
MATCH_FLOOR = 1e-13
#: tolerance of the derivations' linear solves (registry LQ_TOL, double)
DERIVE_TOL = 1e-13
#: solve_ivp methods tried and their rtol grid (half decades, loose to tight); atol = rtol * max|S_f|
SCIPY_METHODS = ("LSODA", "DOP853", "BDF", "Radau", "RK45")
SCIPY_RTOLS = tuple(10.0 ** (-k / 2) for k in range(1, 27))
#: a solve_ivp configuration slower than this per evaluation (mean over the check points) is abandoned
SCIPY_MAX_CALL_S = 0.25
#: repetitions of the Python timing (the minimum mean counts)
PY_REPEATS = 3
#: RK4 steps over the whole horizon tried, coarse to fine (about sqrt 2 apart)
RK4_STEPS = tuple(sorted({int(round(b * 2 ** k)) for k in range(0, 24) for b in (1.0, 1.5)}))
#: at most this many RK4 steps over the horizon, and not beyond a projected mean cost per call
RK4_MAX_STEPS = 1 << 20
RK4_MAX_CALL_S = 1.0
#: calls are budget-limited in multiples of this: every block of BLOCK consecutive table entries
#: covers the horizon evenly, so a partial cycle of the table still samples all of it
BLOCK = 8
SEED = 2011


# -- systems ---------------------------------------------------------------------------------

@dataclass
class System:
    """One LQ problem: dS/dt = -(Q + A(t)' S + S A(t) - S M S), S(t_f) = S_f, M = B R^-1 B'."""

    name: str
    n: int
    A: object  # t -> ndarray (n, n)
    M: np.ndarray
    Q: np.ndarray
    Sf: np.ndarray
    G: np.ndarray  # R^-1 B': K = G S
    tf: float  # horizon end (and length: the table spans the time to go in [0, tf])
    a_c: list[str]  # C lines defining ``A`` (double[n*n] or pointer) from the time to go ``s``
    arg: str  # "t_tf": kernels take (t, tf); "tau": kernels take the time to go
    kernels: list[str] = field(default_factory=list)
    doc: str = ""

    def time_to_go(self, x: float) -> float:
        return self.tf - x if self.arg == "t_tf" else x

    def c_time_to_go(self, x: str) -> str:
        return f"TF_{self.name} - {x}" if self.arg == "t_tf" else x


def two_dof_system() -> System:
    """Table 7-1."""
    I2 = np.eye(2)
    B = np.array([[0.0], [1.0]])
    return System(
        "two_dof", 2, lambda t: np.array([[0.0, 1.0], [math.sin(t), 0.0]]), B @ B.T, I2, I2.copy(), B.T.copy(), 20.0,
        ["double A[4];", "A[0] = 0.0;", "A[1] = 1.0;", "A[2] = sin(TF_two_dof - s);", "A[3] = 0.0;"],
        "t_tf", doc="Table 7-1, A(t) = [[0, 1], [sin t, 0]], Q = R = S_f = I, t_f = 20 s")


def cwh_system(name: str, params: dict) -> System:
    """A CWH instance from its manifest generation parameters."""
    from apogen.harness.check.reference import cwh_matrix

    n = float(params["n"])
    A = cwh_matrix(n)
    B = np.vstack([np.zeros((3, 3)), np.eye(3)])
    Ri = np.diag(1.0 / np.array(params["r_diag"], float))
    return System(
        name, 6, lambda t, A=A: A, B @ Ri @ B.T, np.diag(np.array(params["q_diag"], float)),
        np.diag(np.array(params["sf_diag"], float)), Ri @ B.T, float(params["tf"]),
        [f"const double *A = A_{name};"], "tau",
        doc=f"CWH, n = {n:g} rad/s, tf = {float(params['tf']):g} s")


def systems_of(manifest: dict, only: list[str] | None) -> tuple[list[System], list[tuple[str, str]]]:
    """The benchmarked systems with their selected kernels, and the LQ functions left out (why)."""
    two = two_dof_system()
    by_name: dict[str, System] = {}
    skipped = []
    selected = []
    lq = [f for f in manifest["functions"] if f["name"].startswith("apo_lq_")]
    names = {f["name"].removeprefix("apo_"): f for f in lq}
    if only:
        want = []
        for w in only:
            w = w.removeprefix("apo_")
            hits = ([w] if w in names else [f"lq_{w}"] if f"lq_{w}" in names
                    else [n for n in names if n.startswith(f"lq_{w}_")])
            if not hits:
                raise BenchError(f"unknown LQ function or system: {w} (known: {', '.join(names)})")
            want += hits
        want = list(dict.fromkeys(want))
    else:
        want = list(names)
    for n in want:
        f = names[n]
        ins = [a["name"] for a in f["arguments"] if a["direction"] == "in"]
        if f["family"] == "lq_two_dof" and ins == ["t", "tf"]:
            sys_ = by_name.setdefault("two_dof", two)
        elif f["family"] == "lq_cwh" and ins == ["tau"] and n.endswith("_gain"):
            inst = n.removeprefix("lq_").removesuffix("_gain")
            sys_ = by_name.get(inst) or by_name.setdefault(inst, cwh_system(inst, f["generation_parameters"]))
        else:
            skipped.append((n, f"family {f['family']} ({', '.join(ins)}): no DRE alternative in this benchmark"))
            continue
        sys_.kernels.append(n)
        selected.append(n)
    if not selected:
        raise BenchError("no LQ function to benchmark")
    return sorted(by_name.values(), key=lambda s: s.arg != "t_tf"), skipped


# -- input tables ------------------------------------------------------------------------------

#: stratum offset of each block of BLOCK entries: the first block samples the middle of every
#: eighth of the horizon, the first two blocks every sixteenth, and so on
OFFSETS = (4, 0, 6, 2, 5, 1, 7, 3)


def strata_order(rng=None, nt: int = TABLE, block: int = BLOCK) -> list[int]:
    """Stratum (0..nt-1, of width horizon/nt) of each table entry, in call order.

    Entry j of block b lies in stratum 8 j + OFFSETS[b] (slots shuffled within the block): every
    block covers the horizon evenly, the first one (the minimum of calls per repetition) with its
    mean at the middle, the first two (the check points) one per sixteenth of it.
    """
    if nt != 64 or block != 8:
        raise BenchError("the stratified table is laid out for 64 entries in blocks of 8")
    order = []
    for b in range(nt // block):
        slots = list(range(block)) if rng is None else [int(j) for j in rng.permutation(block)]
        order += [8 * j + OFFSETS[b] for j in slots]
    return order


def time_table(sys_: System, rng, nt: int = TABLE) -> np.ndarray:
    """Times to go s in [0, tf], one per stratum of width tf/nt, in :func:`strata_order`."""
    order = strata_order(rng, nt)
    return np.array([(k + rng.uniform(0.0, 1.0)) / nt * sys_.tf for k in order])


def kernel_inputs(sys_: System, s: np.ndarray) -> np.ndarray:
    """The kernels' scalar input per table entry: t = tf - s (2-DOF) or tau = s (CWH)."""
    return sys_.tf - s if sys_.arg == "t_tf" else s.copy()


# -- references and errors -----------------------------------------------------------------------

def dre_rhs(sys_: System):
    def rhs(t, y):
        S = y.reshape(sys_.n, sys_.n)
        A = sys_.A(t)
        return -(sys_.Q + A.T @ S + S @ A - (S @ sys_.M) @ S).ravel()

    return rhs


def reference(sys_: System, s: np.ndarray) -> np.ndarray:
    """S at the times to go s: tight DOP853 (LTV) or short-step expm of the Hamiltonian (LTI)."""
    from scipy.integrate import solve_ivp
    from scipy.linalg import expm

    n = sys_.n
    idx = np.argsort(s)
    out = np.empty((len(s), n, n))
    if sys_.arg == "t_tf":
        ts = sys_.tf - s[idx]
        sol = solve_ivp(dre_rhs(sys_), (sys_.tf, min(ts.min(), sys_.tf - 1e-9)), sys_.Sf.ravel(), method="DOP853",
                        rtol=1e-13, atol=1e-13, t_eval=ts)
        if sol.status != 0:
            raise BenchError(f"{sys_.name}: reference integration failed: {sol.message}")
        out[idx] = sol.y.T.reshape(-1, n, n)
        return out
    A = sys_.A(0.0)
    H = np.block([[A, -sys_.M], [-sys_.Q, -A.T]])
    d = 0.05  # s: expm(-H d) stays well conditioned
    E = expm(-H * d)
    S = sys_.Sf.copy()

    def advance(S, E_):
        X = E_ @ np.vstack([np.eye(n), S])
        S = np.linalg.solve(X[:n].T, X[n:].T).T
        return 0.5 * (S + S.T)

    j = 0
    for i in idx:
        while (j + 1) * d <= s[i]:
            S = advance(S, E)
            j += 1
        s0 = j * d
        out[i] = advance(S, expm(-H * (s[i] - s0))) if s[i] > s0 else S
    return out


def rel_error(S: np.ndarray, ref: np.ndarray) -> float:
    """max |S - S_ref| over the points and entries, relative to max |S_ref| over them."""
    S, ref = np.asarray(S), np.asarray(ref)
    if not np.all(np.isfinite(S)):
        return math.inf
    return float(np.abs(S - ref).max() / np.abs(ref).max())


# -- scipy ---------------------------------------------------------------------------------------

@dataclass
class ScipyConfig:
    method: str
    rtol: float
    err: float
    s_per_call: float  # mean over the check points
    nfev: float
    S: np.ndarray = field(default=None, repr=False)  # at the check points

    @property
    def label(self) -> str:
        return f"{self.method} {self.rtol:.0e}".replace("e-0", "e-")


def scipy_eval(sys_: System, s: np.ndarray, method: str, rtol: float, limit_s: float = math.inf):
    """S and K at the times to go ``s``, one solve_ivp from tf back to t = tf - s per point.

    Returns (S, seconds per evaluation, mean nfev), or None when the points take more than
    ``limit_s`` per evaluation on average (stopped early).
    """
    from scipy.integrate import solve_ivp

    rhs = dre_rhs(sys_)
    atol = rtol * float(np.abs(sys_.Sf).max())
    n = sys_.n
    out = np.full((len(s), n, n), np.nan)
    total, nfev = 0.0, 0
    budget = limit_s * len(s)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        for i, si in enumerate(s):
            t0 = time.perf_counter()
            t = sys_.tf - si
            if t == sys_.tf:
                S = sys_.Sf.copy()
            else:
                sol = solve_ivp(rhs, (sys_.tf, t), sys_.Sf.ravel(), method=method, rtol=rtol, atol=atol)
                S = sol.y[:, -1].reshape(n, n) if sol.status == 0 else np.full((n, n), np.nan)
                nfev += sol.nfev
            _ = sys_.G @ S  # the gain K, which the kernels return too
            total += time.perf_counter() - t0
            out[i] = S
            # the first BLOCK check points cover the horizon evenly: their mean is representative
            if total > budget or (i + 1 == BLOCK < len(s) and total > limit_s * BLOCK):
                return None
    return out, total / len(s), nfev / len(s)


def scipy_ladder(sys_: System, s: np.ndarray, ref: np.ndarray, min_target: float) -> list[ScipyConfig]:
    """Every (method, rtol) tried, with its error and time, searching per method for the loosest
    rtol of the grid within the tightest target of the system.

    Per method: from rtol = 10^-0.5 in steps of one to three decades (by how far the error is from
    the target), then bisection on the half-decade grid between the last rtol outside the target
    and the first within. A method stops when it is slower than SCIPY_MAX_CALL_S per evaluation or
    than 1.5 times a configuration already within every target (tighter rtols only cost more), or
    when its error has stopped improving (three tries without halving).
    """
    configs: list[ScipyConfig] = []
    best_all = math.inf

    def attempt(method: str, i: int) -> ScipyConfig | None:
        r = scipy_eval(sys_, s, method, SCIPY_RTOLS[i], min(SCIPY_MAX_CALL_S, 1.5 * best_all))
        if r is None:
            return None
        c = ScipyConfig(method, SCIPY_RTOLS[i], rel_error(r[0], ref), r[1], r[2], r[0])
        configs.append(c)
        return c

    for method in SCIPY_METHODS:
        errs: list[float] = []
        i, fail = 0, -1
        while i < len(SCIPY_RTOLS):
            c = attempt(method, i)
            if c is None:
                break
            if c.err <= min_target:
                best_all = min(best_all, c.s_per_call)
                ok = i
                while ok - fail > 1:
                    mid = (ok + fail) // 2
                    m = attempt(method, mid)
                    if m is not None and m.err <= min_target:
                        ok = mid
                        best_all = min(best_all, m.s_per_call)
                    else:
                        fail = mid
                break
            errs.append(c.err)
            finite = [e for e in errs if math.isfinite(e)]
            if len(finite) >= 4 and min(finite[-3:]) > 0.5 * min(finite[:-3]):
                break
            fail = i
            decades = 1 if not math.isfinite(c.err) else min(3, max(1, int(math.log10(c.err / min_target))))
            i = min(i + 2 * decades, len(SCIPY_RTOLS) - 1) if i < len(SCIPY_RTOLS) - 1 else len(SCIPY_RTOLS)
    return configs


def pick_scipy(configs: list[ScipyConfig], target: float) -> tuple[ScipyConfig, bool]:
    """The fastest configuration within the target (matched), else the most accurate one."""
    ok = [c for c in configs if c.err <= target]
    if ok:
        return min(ok, key=lambda c: c.s_per_call), True
    return min(configs, key=lambda c: (c.err, c.s_per_call)), False


def retime_scipy(sys_: System, s: np.ndarray, c: ScipyConfig, repeats: int = PY_REPEATS) -> float:
    best = c.s_per_call
    for _ in range(max(0, repeats - 1)):
        best = min(best, scipy_eval(sys_, s, c.method, c.rtol)[1])
    return best


# -- the C driver --------------------------------------------------------------------------------

def _arr(name: str, x, kind: str = "static const double") -> str:
    x = np.asarray(x, float).ravel()
    return f"{kind} {name}[{x.size}] = {{" + ", ".join(_c(v) for v in x) + "};"


_HEAD = """\
/* apogen bench_lq driver: generated LQ kernels and fixed-step RK4 of the DRE on the same inputs.
 *   drv out                      status and S of every generated kernel on every table entry
 *   drv cal SYSTEM H             RK4 with step H on every table entry, in one pass over the horizon
 *   drv rk4 SYSTEM H N           RK4 with step H on the first N table entries, one call each
 *   drv time CALLS BUDGET_NS JOB...   JOB: a:KERNEL:REPEATS or r:SYSTEM:H:REPEATS
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
"""

_COMMON = """\
#define NT {nt}
#define BLOCK {block}

/* every timing loop stores its accumulated outputs here: they stay live */
static volatile double sink;

static double now_ns(void)
{{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}}

static void print_vec(const double *x, int n)
{{
    int i;
    for (i = 0; i < n; ++i) {{
        printf(" %.17g", x[i]);
    }}
}}

typedef double (*runner)(long calls, double h);

/* Probes of BLOCK, 2 BLOCK, ... calls up to budget_ns / 16 (warm-up and cost estimate) cap the
 * calls per repetition at budget_ns (in whole blocks); then the repetitions, the fastest counts. */
static void measure(const char *label, runner r, double h, long calls, double budget_ns, int repeats)
{{
    long probe = calls < BLOCK ? calls : BLOCK;
    double t0 = r(probe, h), per, best = 1e300;
    long n = calls;
    int rep;
    while (probe < calls && t0 < budget_ns / 16.0) {{
        probe = 2 * probe < calls ? 2 * probe : calls;
        t0 = r(probe, h);
    }}
    per = t0 / (double)probe;
    if (per * (double)calls > budget_ns && calls > BLOCK) {{
        n = (long)(budget_ns / per) / BLOCK * BLOCK;
        if (n < BLOCK) {{
            n = BLOCK;
        }}
    }}
    for (rep = 0; rep < repeats; ++rep) {{
        const double t = r(n, h) / (double)n;
        if (t < best) {{
            best = t;
        }}
    }}
    printf("TIME %s %.6g %ld\\n", label, best, n);
    fflush(stdout);
}}
"""


def _system_c(sys_: System, x: np.ndarray) -> list[str]:
    """Table, matrices, DRE right-hand side, RK4, runners and calibration pass of one system."""
    nm, n = sys_.name, sys_.n
    nn, m = n * n, sys_.G.shape[0]
    order = np.argsort(np.array([sys_.time_to_go(float(v)) for v in x]), kind="stable")
    L = [f"/* ---- {nm}: {sys_.doc} ---- */",
         f"#define TF_{nm} {_c(sys_.tf)}",
         _arr(f"in_{nm}", x),
         f"static const int ord_{nm}[NT] = {{" + ", ".join(str(int(i)) for i in order) + "};",
         _arr(f"Q_{nm}", sys_.Q), _arr(f"M_{nm}", sys_.M), _arr(f"SF_{nm}", sys_.Sf), _arr(f"G_{nm}", sys_.G)]
    if sys_.arg == "tau":
        L.append(_arr(f"A_{nm}", sys_.A(0.0)))
    L += [
        f"/* dS/ds = Q + A' S + S A - S M S in the time to go s (dense {n}x{n} arithmetic) */",
        f"static void f_{nm}(double s, const double S[{nn}], double dS[{nn}])",
        "{",
        *[f"    {line}" for line in sys_.a_c],
        f"    double SM[{nn}];",
        "    int i, j, k;",
        "    (void)s;",
        f"    for (i = 0; i < {n}; ++i) {{",
        f"        for (j = 0; j < {n}; ++j) {{",
        "            double acc = 0.0;",
        f"            for (k = 0; k < {n}; ++k) {{",
        f"                acc += S[i * {n} + k] * M_{nm}[k * {n} + j];",
        "            }",
        f"            SM[i * {n} + j] = acc;",
        "        }",
        "    }",
        f"    for (i = 0; i < {n}; ++i) {{",
        f"        for (j = 0; j < {n}; ++j) {{",
        f"            double acc = Q_{nm}[i * {n} + j];",
        f"            for (k = 0; k < {n}; ++k) {{",
        f"                acc += A[k * {n} + i] * S[k * {n} + j] + S[i * {n} + k] * A[k * {n} + j]"
        f" - SM[i * {n} + k] * S[k * {n} + j];",
        "            }",
        f"            dS[i * {n} + j] = acc;",
        "        }",
        "    }",
        "}",
        "",
        "/* one classical RK4 step from s to s + h */",
        f"static void step_{nm}(double s, double h, double S[{nn}])",
        "{",
        f"    double k1[{nn}], k2[{nn}], k3[{nn}], k4[{nn}], y[{nn}];",
        "    int i;",
        f"    f_{nm}(s, S, k1);",
        f"    for (i = 0; i < {nn}; ++i) {{",
        "        y[i] = S[i] + 0.5 * h * k1[i];",
        "    }",
        f"    f_{nm}(s + 0.5 * h, y, k2);",
        f"    for (i = 0; i < {nn}; ++i) {{",
        "        y[i] = S[i] + 0.5 * h * k2[i];",
        "    }",
        f"    f_{nm}(s + 0.5 * h, y, k3);",
        f"    for (i = 0; i < {nn}; ++i) {{",
        "        y[i] = S[i] + h * k3[i];",
        "    }",
        f"    f_{nm}(s + h, y, k4);",
        f"    for (i = 0; i < {nn}; ++i) {{",
        "        S[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);",
        "    }",
        "}",
        "",
        f"static void gain_{nm}(const double S[{nn}], double K[{m * n}])",
        "{",
        "    int i, j, k;",
        f"    for (i = 0; i < {m}; ++i) {{",
        f"        for (j = 0; j < {n}; ++j) {{",
        "            double acc = 0.0;",
        f"            for (k = 0; k < {n}; ++k) {{",
        f"                acc += G_{nm}[i * {n} + k] * S[k * {n} + j];",
        "            }",
        f"            K[i * {n} + j] = acc;",
        "        }",
        "    }",
        "}",
        "",
        "/* S and K at the kernel's input x: from S_f at s = 0, floor(s/h) steps of h, then one",
        " * step of the remainder (s = the time to go of x) */",
        f"static void rk4_{nm}(double x, double h, double S[{nn}], double K[{m * n}])",
        "{",
        f"    const double s = {sys_.c_time_to_go('x')};",
        "    const long nfull = (long)(s / h);",
        "    const double rem = s - (double)nfull * h;",
        "    long j;",
        f"    memcpy(S, SF_{nm}, sizeof(double) * {nn});",
        "    for (j = 0; j < nfull; ++j) {",
        f"        step_{nm}((double)j * h, h, S);",
        "    }",
        "    if (rem > 0.0) {",
        f"        step_{nm}((double)nfull * h, rem, S);",
        "    }",
        f"    gain_{nm}(S, K);",
        "}",
        "",
        f"static double run_rk4_{nm}(long calls, double h)",
        "{",
        f"    double S[{nn}], K[{m * n}];",
        "    double acc = 0.0;",
        "    long i;",
        "    const double t0 = now_ns();",
        "    double t1;",
        "    for (i = 0; i < calls; ++i) {",
        f"        rk4_{nm}(in_{nm}[i % NT], h, S, K);",
        f"        acc += S[0] + K[{m * n - 1}];",
        "    }",
        "    t1 = now_ns();",
        "    sink = acc;",
        "    return t1 - t0;",
        "}",
        "",
        "/* the same RK4 on every table entry in one pass: the entries in increasing time to go share",
        " * the full steps (the same operations as rk4_ per entry, so the same results) */",
        f"static void cal_{nm}(double h)",
        "{",
        f"    static double res[NT][{nn}];",
        f"    double S[{nn}], T[{nn}], K[{m * n}];",
        "    long j = 0;",
        "    int q, k;",
        "    double t0, t1;",
        "    t0 = now_ns();",
        f"    memcpy(S, SF_{nm}, sizeof S);",
        "    for (q = 0; q < NT; ++q) {",
        f"        const int e = ord_{nm}[q];",
        f"        const double x = in_{nm}[e];",
        f"        const double s = {sys_.c_time_to_go('x')};",
        "        const long nfull = (long)(s / h);",
        "        const double rem = s - (double)nfull * h;",
        "        while (j < nfull) {",
        f"            step_{nm}((double)j * h, h, S);",
        "            ++j;",
        "        }",
        "        memcpy(T, S, sizeof T);",
        "        if (rem > 0.0) {",
        f"            step_{nm}((double)nfull * h, rem, T);",
        "        }",
        f"        gain_{nm}(T, K);",
        "        memcpy(res[e], T, sizeof T);",
        "    }",
        "    t1 = now_ns();",
        '    printf("PASS %.6g %ld\\n", t1 - t0, j);',
        "    for (k = 0; k < NT; ++k) {",
        '        printf("CAL %d", k);',
        f"        print_vec(res[k], {nn});",
        '        printf("\\n");',
        "    }",
        "}",
    ]
    return L


def _kernel_c(sys_: System, name: str) -> list[str]:
    nm, n = sys_.name, sys_.n
    nn, m = n * n, sys_.G.shape[0]
    args = f"in_{nm}[k], TF_{nm}" if sys_.arg == "t_tf" else f"in_{nm}[k]"
    return [
        f"static double run_apo_{name}(long calls, double h)",
        "{",
        f"    double S[{nn}], K[{m * n}];",
        "    double acc = 0.0;",
        "    long i;",
        "    const double t0 = now_ns();",
        "    double t1;",
        "    (void)h;",
        "    for (i = 0; i < calls; ++i) {",
        "        const int k = (int)(i % NT);",
        f"        acc += (double)apo_{name}({args}, S, K);",
        f"        acc += S[0] + K[{m * n - 1}];",
        "    }",
        "    t1 = now_ns();",
        "    sink = acc;",
        "    return t1 - t0;",
        "}",
        "",
        f"static void out_{name}(void)",
        "{",
        f"    double S[{nn}], K[{m * n}];",
        "    int k;",
        "    for (k = 0; k < NT; ++k) {",
        f"        const int st = apo_{name}({args}, S, K);",
        f'        printf("OUT {name} %d %d", k, st);',
        f"        print_vec(S, {nn});",
        '        printf("\\n");',
        "    }",
        "}",
    ]


def _if_system(sys_: System, body: list[str], indent: int) -> list[str]:
    pad = " " * indent
    return [f'{pad}if (strcmp(argv[2], "{sys_.name}") == 0) {{', *[f"{pad}    {b}" for b in body], f"{pad}}}"]


def driver_source(systems: list[System], inputs: dict[str, np.ndarray]) -> str:
    """The C program over ``systems`` (their kernels) with their input tables ``inputs``."""
    L = [_HEAD]
    for fam in sorted({"lq_two_dof" if s.arg == "t_tf" else "lq_cwh" for s in systems}):
        L.append(f'#include "apo_{fam}.h"')
    L.append(_COMMON.format(nt=TABLE, block=BLOCK))
    for sys_ in systems:
        L += _system_c(sys_, inputs[sys_.name])
        for k in sys_.kernels:
            L += _kernel_c(sys_, k)
    kernels = [(k, s) for s in systems for k in s.kernels]
    L += [
        "struct entry { const char *name; runner run; };",
        "static const struct entry kernels[] = {",
        *[f'    {{"{k}", run_apo_{k}}},' for k, _ in kernels],
        "    {0, 0}",
        "};",
        "static const struct entry rk4s[] = {",
        *[f'    {{"{s.name}", run_rk4_{s.name}}},' for s in systems],
        "    {0, 0}",
        "};",
        "",
        "static runner find(const struct entry *t, const char *name)",
        "{",
        "    for (; t->name; ++t) {",
        "        if (strcmp(t->name, name) == 0) {",
        "            return t->run;",
        "        }",
        "    }",
        '    fprintf(stderr, "unknown: %s\\n", name);',
        "    exit(2);",
        "}",
        "",
        "int main(int argc, char **argv)",
        "{",
        '    if (argc >= 2 && strcmp(argv[1], "out") == 0) {',
        *[f"        out_{k}();" for k, _ in kernels],
        "        return 0;",
        "    }",
        '    if (argc == 4 && strcmp(argv[1], "cal") == 0) {',
        "        const double h = atof(argv[3]);",
        *[line for s in systems for line in _if_system(s, [f"cal_{s.name}(h);", "return 0;"], 8)],
        "        return 2;",
        "    }",
        '    if (argc == 5 && strcmp(argv[1], "rk4") == 0) {',
        "        const double h = atof(argv[3]);",
        "        const int m = atoi(argv[4]);",
        "        int k;",
        f"        double S[{max(s.n * s.n for s in systems)}], K[{max(s.G.size for s in systems)}];",
        "        for (k = 0; k < m && k < NT; ++k) {",
        *[line for s in systems for line in _if_system(
            s, [f"rk4_{s.name}(in_{s.name}[k], h, S, K);", 'printf("RK4 %d", k);', f"print_vec(S, {s.n * s.n});",
                'printf("\\n");'], 12)],
        "        }",
        "        return 0;",
        "    }",
        '    if (argc >= 4 && strcmp(argv[1], "time") == 0) {',
        "        const long calls = atol(argv[2]);",
        "        const double budget_ns = atof(argv[3]);",
        "        int a;",
        "        for (a = 4; a < argc; ++a) {",
        "            char buf[256];",
        "            char *kind, *name, *p3, *p4;",
        "            strncpy(buf, argv[a], sizeof buf - 1);",
        "            buf[sizeof buf - 1] = 0;",
        '            kind = strtok(buf, ":");',
        '            name = strtok(0, ":");',
        '            p3 = strtok(0, ":");',
        '            p4 = strtok(0, ":");',
        "            if (!kind || !name || !p3) {",
        "                return 2;",
        "            }",
        "            if (kind[0] == 'a') {",
        "                measure(argv[a], find(kernels, name), 0.0, calls, budget_ns, atoi(p3));",
        "            } else {",
        "                if (!p4) {",
        "                    return 2;",
        "                }",
        "                measure(argv[a], find(rk4s, name), atof(p3), calls, budget_ns, atoi(p4));",
        "            }",
        "        }",
        "        return 0;",
        "    }",
        '    fprintf(stderr, "usage: drv out | cal SYSTEM H | time CALLS BUDGET_NS JOB...\\n");',
        "    return 2;",
        "}",
    ]
    return "\n".join(L) + "\n"


class Driver:
    """The compiled driver: the generated LQ sources (flight flags) and the benchmark program."""

    def __init__(self, gen_dir: Path, work: Path):
        from apogen.harness.build.library import compile_strict

        self.gen, self.work = Path(gen_dir), Path(work)
        self.objs = [str(o) for o in compile_strict(self.gen, self.work / "apo", opt="-O2")]
        self.exe = self.work / "drv"

    def build(self, systems: list[System], inputs: dict[str, np.ndarray]) -> None:
        src = self.work / "driver.c"
        src.write_text(driver_source(systems, inputs), encoding="utf-8")
        obj = self.work / "driver.o"
        _gcc([*CFLAGS, "-Wall", "-I", str(self.gen), "-c", str(src), "-o", str(obj)], self.work)
        _gcc([*CFLAGS, "-o", str(self.exe), str(obj), *self.objs, "-lm"], self.work)

    def run(self, *args: str) -> str:
        res = subprocess.run([str(self.exe), *args], capture_output=True, text=True)
        if res.returncode != 0:
            raise BenchError(f"driver {' '.join(args[:3])} failed ({res.returncode}):\n{res.stderr[-2000:]}")
        return res.stdout

    def outputs(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """kernel -> (statuses[NT], S[NT, n*n]) of the generated functions on the tables."""
        rows: dict[str, dict[int, tuple[int, list[float]]]] = {}
        for line in self.run("out").splitlines():
            p = line.split()
            if p and p[0] == "OUT":
                rows.setdefault(p[1], {})[int(p[2])] = (int(p[3]), [float(v) for v in p[4:]])
        return {k: (np.array([v[i][0] for i in range(TABLE)]), np.array([v[i][1] for i in range(TABLE)]))
                for k, v in rows.items()}

    def calibrate(self, sys_: System, h: float) -> tuple[np.ndarray, float, int]:
        """RK4 S on every table entry for step h; the pass's ns and number of full steps."""
        S = np.full((TABLE, sys_.n * sys_.n), np.nan)
        ns, steps = math.nan, 0
        for line in self.run("cal", sys_.name, repr(h)).splitlines():
            p = line.split()
            if p[0] == "PASS":
                ns, steps = float(p[1]), int(p[2])
            elif p[0] == "CAL":
                S[int(p[1])] = [float(v) for v in p[2:]]
        return S.reshape(TABLE, sys_.n, sys_.n), ns, steps

    def rk4_direct(self, sys_: System, h: float, m: int) -> np.ndarray:
        """RK4 S on the first ``m`` table entries by the per-call function the timing loop calls."""
        S = np.full((m, sys_.n * sys_.n), np.nan)
        for line in self.run("rk4", sys_.name, repr(h), str(m)).splitlines():
            p = line.split()
            if p and p[0] == "RK4":
                S[int(p[1])] = [float(v) for v in p[2:]]
        return S.reshape(m, sys_.n, sys_.n)

    def time(self, jobs: list[str], calls: int, budget_ns: float) -> dict[str, tuple[float, int]]:
        out = {}
        for line in self.run("time", str(calls), repr(budget_ns), *jobs).splitlines():
            p = line.split()
            if p and p[0] == "TIME":
                out[p[1]] = (float(p[2]), int(p[3]))
        missing = [j for j in jobs if j not in out]
        if missing:
            raise BenchError(f"no timing for {', '.join(missing)}")
        return out


# -- RK4 ladder ----------------------------------------------------------------------------------

@dataclass
class Rk4Config:
    steps: int  # over the whole horizon
    h: float
    err: float
    ns_per_call: float  # projected from the calibration pass (the timing run measures it)
    S: np.ndarray = field(default=None, repr=False)  # at the check points


def rk4_ladder(drv: Driver, sys_: System, s: np.ndarray, ref: np.ndarray, min_target: float) -> list[Rk4Config]:
    """RK4 for RK4_STEPS steps over the horizon, coarse to fine, until the tightest target is met,
    RK4_MAX_STEPS or a projected cost per call of RK4_MAX_CALL_S is passed, or the error stops
    improving."""
    out: list[Rk4Config] = []
    mean_s = float(np.mean(s))
    per_step = math.nan
    errs: list[float] = []
    for N in (n for n in RK4_STEPS if n <= RK4_MAX_STEPS):
        h = sys_.tf / N
        if math.isfinite(per_step) and per_step * (mean_s / h + 1) > RK4_MAX_CALL_S * 1e9:
            break
        S, ns, steps = drv.calibrate(sys_, h)
        per_step = ns / max(steps, 1)
        err = rel_error(S[:CHECK], ref)
        out.append(Rk4Config(N, h, err, per_step * (mean_s / h + 1), S[:CHECK]))
        errs.append(err)
        if err <= min_target:
            break
        finite = [e for e in errs if math.isfinite(e)]
        if len(finite) >= 5 and min(finite[-4:]) > 0.5 * min(finite[:-4]):
            break
    return out


def pick_rk4(configs: list[Rk4Config], target: float) -> tuple[Rk4Config, bool]:
    """The fewest steps from which every finer step tried stays within the target (matched),
    else the finest step tried (its cost is a lower bound of the cost at the target)."""
    for i, c in enumerate(configs):
        if all(d.err <= target for d in configs[i:]):
            return c, True
    return configs[-1], False


# -- generator time ------------------------------------------------------------------------------

@dataclass
class GenTimes:
    system_s: dict[str, float] = field(default_factory=dict)  # derivation of the whole system
    derive_s: dict[str, float] = field(default_factory=dict)  # per kernel (assembly / derivation)
    lower_s: dict[str, float] = field(default_factory=dict)
    ops_now: dict[str, int] = field(default_factory=dict)
    note: str = ""


def generator_times(systems: list[System]) -> GenTimes:
    """Time the derivations and lowerings of the selected kernels (SymPy cache cleared first).

    2-DOF: ``two_dof_kernels(Config().series, 1e-13)`` as a whole (it derives every method and
    order), with the share of each kernel's assembly (``series_kernel``); CWH:
    ``lti_gain_kernel(inst, 1e-13)`` per instance of ``Config().lq``. Then ``lower`` per kernel.
    """
    from sympy.core.cache import clear_cache

    from apogen.config import Config
    from apogen.emit import lower
    from apogen.derive import lq_kernels

    cfg = Config()
    g = GenTimes()
    wanted = {k for s in systems for k in s.kernels}
    kernels = {}
    clear_cache()
    for sys_ in systems:
        if sys_.arg == "t_tf":
            orig = getattr(lq_kernels, "series_kernel", None)
            assembly: dict[str, float] = {}

            def timed(*a, **kw):
                t0 = time.perf_counter()
                k = orig(*a, **kw)
                assembly[k.name] = time.perf_counter() - t0
                return k

            if orig is not None:
                lq_kernels.series_kernel = timed
            try:
                t0 = time.perf_counter()
                ks = lq_kernels.two_dof_kernels(cfg.series, DERIVE_TOL)
                g.system_s[sys_.name] = time.perf_counter() - t0
            finally:
                if orig is not None:
                    lq_kernels.series_kernel = orig
            for k in ks:
                if k.name in wanted:
                    kernels[k.name] = k
                    if k.name in assembly:
                        g.derive_s[k.name] = assembly[k.name]
        else:
            inst = next((i for i in cfg.lq if i.name == sys_.name), None)
            if inst is None:
                g.note = f"{sys_.name}: not in Config().lq, derivation not timed"
                continue
            t0 = time.perf_counter()
            k = lq_kernels.lti_gain_kernel(inst, DERIVE_TOL)
            g.system_s[sys_.name] = g.derive_s[k.name] = time.perf_counter() - t0
            kernels[k.name] = k
    for name, k in kernels.items():
        t0 = time.perf_counter()
        f = lower(k, "double")
        g.lower_s[name] = time.perf_counter() - t0
        g.ops_now[name] = int(sum(f.ops.values()))
    return g


# -- the run -------------------------------------------------------------------------------------

@dataclass
class Row:
    name: str
    system: str
    ops: int  # manifest total
    ops_kinds: dict[str, int]
    err_apo: float = math.nan
    target: float = math.nan
    ns_apo: float = math.nan
    calls_apo: int = 0
    scipy: ScipyConfig | None = None
    scipy_matched: bool = False
    ns_scipy: float = math.nan  # Python, ns per evaluation
    rk4: Rk4Config | None = None
    rk4_matched: bool = False
    ns_rk4: float = math.nan
    calls_rk4: int = 0
    rejected: int = 0
    rk4_direct_diff: float = math.nan  # per-call RK4 (the timed function) vs the calibration pass
    S_apo: np.ndarray = field(default=None, repr=False)  # at the check points
    S_ref: np.ndarray = field(default=None, repr=False)


@dataclass
class SystemInfo:
    name: str
    doc: str
    scale: float  # max |S_ref| over the check points
    reference: str
    scipy_tried: int
    rk4_tried: int
    min_target: float
    mean_check: float = math.nan  # mean time to go of the check points / horizon
    mean_table: float = math.nan  # the same for the whole table (the C loops)


@dataclass
class Result:
    rows: list[Row]
    systems: list[SystemInfo]
    gen: GenTimes
    calls: int
    seconds: float
    skipped: list[tuple[str, str]] = field(default_factory=list)


def _say(t_start: float, msg: str) -> None:
    _progress(f"lq: {msg} [{time.perf_counter() - t_start:.0f} s]")


def _snapshot(gen_dir: Path, dest: Path) -> dict:
    """Copy the manifest and the LQ sources the benchmark compiles (the tree may change meanwhile)."""
    dest.mkdir(parents=True, exist_ok=True)
    manifest_text = (gen_dir / "manifest.json").read_text(encoding="utf-8")
    for fam in FAMILIES:
        for ext in (".c", ".h"):
            p = gen_dir / f"apo_{fam}{ext}"
            if p.exists():
                shutil.copy2(p, dest / p.name)
    shutil.copy2(gen_dir / "apo_status.h", dest / "apo_status.h")
    (dest / "manifest.json").write_text(manifest_text, encoding="utf-8")
    return json.loads(manifest_text)


def run(calls: int = 200000, only: list[str] | None = None, gen_dir: Path = GENERATED,
        work_dir: Path | None = None, generator: bool = True) -> Result:
    """Time the selected LQ kernels and their alternatives; see the module docstring."""
    t_start = time.perf_counter()
    if calls < 1:
        raise BenchError("--calls must be positive")
    tmp_ctx = tempfile.TemporaryDirectory(prefix="apogen-bench-lq-") if work_dir is None else None
    tmp = Path(tmp_ctx.name) if tmp_ctx else Path(work_dir)
    try:
        manifest = _snapshot(Path(gen_dir).resolve(), tmp / "gen")
        if manifest["precision"] != "double":
            raise BenchError(f"{gen_dir} is a {manifest['precision']} generation; the benchmark needs double")
        systems, skipped = systems_of(manifest, only)
        entries = {f["name"].removeprefix("apo_"): f for f in manifest["functions"]}

        gen = GenTimes()
        if generator:
            _say(t_start, "timing the derivations and lowerings")
            gen = generator_times(systems)

        _say(t_start, "compiling the generated LQ sources")
        drv = Driver(tmp / "gen", tmp)
        rng = np.random.default_rng(SEED)
        s_tab = {s.name: time_table(s, rng) for s in systems}
        rows = {k: Row(k, s.name, int(sum(entries[k]["ops"].values())), dict(entries[k]["ops"]))
                for s in systems for k in s.kernels}
        # redraw the entries some kernel rejects (same stratum), a few times at most
        for attempt in range(6):
            inputs = {s.name: kernel_inputs(s, s_tab[s.name]) for s in systems}
            drv.build(systems, inputs)
            outs = drv.outputs()
            bad = False
            for s in systems:
                rej = np.zeros(TABLE, bool)
                for k in s.kernels:
                    rej |= outs[k][0] != 0
                if rej.any():
                    bad = True
                    if attempt == 5:
                        for k in s.kernels:
                            rows[k].rejected = int((outs[k][0] != 0).sum())
                    else:
                        w = s.tf / TABLE
                        s_tab[s.name][rej] = (np.floor(s_tab[s.name][rej] / w) + rng.uniform(0, 1, rej.sum())) * w
            if not bad:
                break

        infos: list[SystemInfo] = []
        picks: dict[str, tuple] = {}
        for s in systems:
            chk = s_tab[s.name][:CHECK]
            _say(t_start, f"{s.name}: reference at {CHECK} check points")
            ref = reference(s, chk)
            scale = float(np.abs(ref).max())
            for k in s.kernels:
                S = outs[k][1][:CHECK].reshape(CHECK, s.n, s.n)
                rows[k].S_apo, rows[k].S_ref = S, ref
                rows[k].err_apo = rel_error(S, ref)
                rows[k].target = max(rows[k].err_apo, MATCH_FLOOR)
            min_target = min(rows[k].target for k in s.kernels)
            _say(t_start, f"{s.name}: RK4 step ladder (tightest target {min_target:.1e})")
            rk = rk4_ladder(drv, s, chk, ref, min_target)
            _say(t_start, f"{s.name}: solve_ivp ladder")
            sc = scipy_ladder(s, chk, ref, min_target)
            if not sc:
                raise BenchError(f"{s.name}: no solve_ivp configuration within {SCIPY_MAX_CALL_S} s per call")
            direct: dict[float, float] = {}
            for k in s.kernels:
                rows[k].rk4, rows[k].rk4_matched = pick_rk4(rk, rows[k].target)
                rows[k].scipy, rows[k].scipy_matched = pick_scipy(sc, rows[k].target)
                c = rows[k].rk4
                if c.h not in direct:  # the timed per-call RK4 gives the calibration's S
                    m = BLOCK if c.ns_per_call * BLOCK < 2e9 else 2
                    D = drv.rk4_direct(s, c.h, m)
                    same = np.array_equal(D, c.S[:m], equal_nan=True)
                    direct[c.h] = 0.0 if same else float(np.nanmax(np.abs(D - c.S[:m])) / np.nanmax(np.abs(c.S[:m])))
                rows[k].rk4_direct_diff = direct[c.h]
            infos.append(SystemInfo(
                s.name, s.doc, scale,
                "DOP853 rtol = atol = 1e-13" if s.arg == "t_tf" else "expm of the Hamiltonian in 0.05 s steps",
                len(sc), len(rk), min_target, float(np.mean(chk)) / s.tf, float(np.mean(s_tab[s.name])) / s.tf))
            picks[s.name] = (chk, ref)

        # the C timing run: every kernel, then each distinct RK4 step once
        jobs = [f"a:{k}:{REPEATS}" for s in systems for k in s.kernels]
        rk_jobs: dict[tuple[str, float], str] = {}
        for s in systems:
            for k in s.kernels:
                c = rows[k].rk4
                if (s.name, c.h) not in rk_jobs:
                    one_rep = c.ns_per_call * max(BLOCK, min(calls, BUDGET_S * 1e9 / max(c.ns_per_call, 1.0)))
                    reps = REPEATS if one_rep < 0.5e9 else 2
                    rk_jobs[(s.name, c.h)] = f"r:{s.name}:{c.h!r}:{reps}"
        _say(t_start, f"timing {len(jobs)} kernels and {len(rk_jobs)} RK4 steps in C")
        times = drv.time(jobs + list(rk_jobs.values()), calls, BUDGET_S * 1e9)
        for s in systems:
            for k in s.kernels:
                rows[k].ns_apo, rows[k].calls_apo = times[f"a:{k}:{REPEATS}"]
                rows[k].ns_rk4, rows[k].calls_rk4 = times[rk_jobs[(s.name, rows[k].rk4.h)]]

        _say(t_start, "timing the chosen solve_ivp configurations in Python")
        py_times: dict[tuple[str, str, float], float] = {}
        for s in systems:
            chk, _ = picks[s.name]
            for k in s.kernels:
                c = rows[k].scipy
                key = (s.name, c.method, c.rtol)
                if key not in py_times:
                    py_times[key] = retime_scipy(s, chk, c)
                rows[k].ns_scipy = py_times[key] * 1e9
    finally:
        if tmp_ctx is not None:
            tmp_ctx.cleanup()
    return Result([r for s in systems for r in (rows[k] for k in s.kernels)], infos, gen, calls,
                  time.perf_counter() - t_start, skipped)


# -- report ----------------------------------------------------------------------------------------

def _ns(v: float) -> str:
    if not math.isfinite(v):
        return "-"
    return f"{v:.1f}" if v < 1e4 else f"{v:.3g}"


def _ratio(a: float, b: float, matched: bool) -> str:
    if not (math.isfinite(a) and math.isfinite(b)) or b <= 0:
        return "-"
    r = a / b
    txt = f"{r:.1f}x" if r < 100 else f"{r:.3g}x"
    return txt + ("" if matched else "*")


def _err(v: float, matched: bool = True) -> str:
    if not math.isfinite(v):
        return "inf"
    return f"{v:.1e}" + ("" if matched else "!")


def _ms(d: dict, k: str) -> str:
    return f"{d[k] * 1e3:.1f}" if k in d else "-"


def format_table(result: Result) -> str:
    w = max(len(r.name) for r in result.rows) + 2
    head = (f"{'kernel':<{w}}{'ops':>6}{'apogen':>9}{'scipy':>10}{'C-RK4':>10}{'sci/apo':>11}{'rk4/apo':>11}"
            f"{'err apo':>9}{'err sci':>9}{'err rk4':>9}  {'scipy method rtol':<18}{'RK4 steps':>10}"
            f"{'derive':>8}{'lower':>8}")
    units = (f"{'':<{w}}{'':>6}{'ns/call':>9}{'ns/eval':>10}{'ns/call':>10}{'':>11}{'':>11}"
             f"{'rel':>9}{'rel':>9}{'rel':>9}  {'(Python)':<18}{'/horizon':>10}{'ms':>8}{'ms':>8}")
    lines = [head, units, "-" * len(head)]
    sysinfo = {i.name: i for i in result.systems}
    last = None
    for r in result.rows:
        if r.system != last and last is not None:
            lines.append("")
        last = r.system
        sc, rk = r.scipy, r.rk4
        lines.append(
            f"{r.name:<{w}}{r.ops:>6}{_ns(r.ns_apo):>9}{_ns(r.ns_scipy):>10}{_ns(r.ns_rk4):>10}"
            f"{_ratio(r.ns_scipy, r.ns_apo, r.scipy_matched):>11}{_ratio(r.ns_rk4, r.ns_apo, r.rk4_matched):>11}"
            f"{_err(r.err_apo):>9}{_err(sc.err, r.scipy_matched):>9}{_err(rk.err, r.rk4_matched):>9}  "
            f"{sc.label:<18}{rk.steps:>10}{_ms(result.gen.derive_s, r.name):>8}{_ms(result.gen.lower_s, r.name):>8}")
    lines.append("")
    lines.append(f"{'system':<16}{'kernels':>8}{'derive s':>10}{'lower s':>9}{'max|S|':>10}{'tightest':>10}"
                 f"{'scipy':>7}{'RK4':>6}  description; reference")
    lines.append(f"{'':<16}{'':>8}{'(all)':>10}{'(sel.)':>9}{'':>10}{'target':>10}{'tried':>7}{'tried':>6}")
    for i in result.systems:
        ks = [r.name for r in result.rows if r.system == i.name]
        ds = result.gen.system_s.get(i.name)
        ls = sum(result.gen.lower_s.get(k, 0.0) for k in ks) if result.gen.lower_s else None
        lines.append(f"{i.name:<16}{len(ks):>8}{(f'{ds:.2f}' if ds is not None else '-'):>10}"
                     f"{(f'{ls:.2f}' if ls else '-'):>9}{i.scale:>10.3g}{i.min_target:>10.1e}{i.scipy_tried:>7}"
                     f"{i.rk4_tried:>6}  {i.doc}; {i.reference}")
    notes = [
        "",
        f"apogen, C-RK4: ns per call, both in one C program (gcc {' '.join(CFLAGS)}; the generated sources compiled "
        f"as committed with the flight flags, the loops in another translation unit; the RK4 in the driver's own, free "
        f"to be inlined), the fastest of {REPEATS} "
        f"repetitions of up to {result.calls} calls cycling a table of {TABLE} valid inputs (one per 1/{TABLE} of the "
        f"horizon, ordered so that every block of {BLOCK} calls covers it evenly); a repetition is cut to about "
        f"{BUDGET_S:g} s in whole blocks. The 2-DOF kernels take (t, t_f = 20), the CWH ones tau = t_f - t.",
        "scipy: Python wall time per evaluation of S (and K) at one t: one solve_ivp from t_f back to t of "
        "dS/dt = -(Q + A'S + SA - S B R^-1 B' S), S(t_f) = S_f, atol = rtol * max|S_f|, mean over the "
        f"{CHECK} check points, fastest of {PY_REPEATS} passes. Method and rtol: the fastest configuration within "
        f"the target among {', '.join(SCIPY_METHODS)} and rtol = 10^-0.5 ... 1e-13 in half decades (per method, a "
        "search for the loosest rtol within the system's tightest target; 'tried' counts the configurations run). "
        "Mean time to go of the check points: "
        + ", ".join(f"{i.name} {i.mean_check:.2f}" for i in result.systems) + " of the horizon (C table: "
        + ", ".join(f"{i.mean_table:.2f}" for i in result.systems) + "); the cost grows with it.",
        "C-RK4: classical RK4 of the same DRE in the time to go, written as a user would (dense n x n loops, no "
        "use of sparsity or symmetry), fixed step h = horizon / 'RK4 steps', floor(s/h) steps then one step of "
        "the remainder; the fewest steps (sqrt-2 ladder) from which every finer step tried stays within the target.",
        f"err: max |S - S_ref| over the check points and entries, relative to max|S_ref| over them ('max|S|'). Check "
        f"points: the first {CHECK} table entries, one per 1/{CHECK} of the horizon. S_ref: 2-DOF, S* by DOP853 at "
        "rtol = atol = 1e-13; CWH, the exact propagation [U; V] <- expm(-H d) [I; S], S = V U^-1, in steps "
        "d <= 0.05 s (independent of the modal form the generated gains use).",
        f"matched accuracy: the target of each row is its own 'err apo', raised to {MATCH_FLOOR:g} when below; "
        "for the 2-DOF series that is the series' truncation error against S* (not the integrators' usual "
        "tolerances), so the alternatives only have to be as good as that order of the series.",
    ]
    floor = [r.name for r in result.rows if r.err_apo < MATCH_FLOOR]
    if floor:
        notes.append(f"  raised to {MATCH_FLOOR:g}: {', '.join(floor)} (err apo "
                     + ", ".join(f"{r.err_apo:.0e}" for r in result.rows if r.err_apo < MATCH_FLOOR)
                     + ", at the level of the reference itself): there the alternatives are allowed to be less "
                     "accurate than the generated gain, which favours them.")
    loose = [r for r in result.rows if r.scipy_matched and r.rk4_matched and r.scipy.err < 0.5 * r.target
             and r.rk4.err < 0.5 * r.target]
    if loose:
        notes.append(f"  over-matched: for {len(loose)} rows the loosest rtol tried and the coarsest RK4 step "
                     "that is stable are already more accurate than the generated kernel (err sci, err rk4 < err "
                     "apo): the ratios there overstate the cost of the alternatives at equal accuracy.")
    notes.append(f"limits: solve_ivp configurations slower than {SCIPY_MAX_CALL_S:g} s per evaluation (or 1.5 times "
                 f"one already within every target) are abandoned; RK4 goes up to {RK4_MAX_STEPS} steps per horizon "
                 f"(and {RK4_MAX_CALL_S:g} s per call). ! marks an err above the target, * the ratio of such a row: "
                 "scipy then shows its most accurate configuration run, RK4 its finest step (unstable steps give "
                 "inf); the cost at matched accuracy would be higher.")
    capped = sorted({(r.system, r.rk4.steps, r.calls_rk4) for r in result.rows if r.calls_rk4 < result.calls})
    if capped:
        notes.append("C-RK4 calls per repetition: " + "; ".join(f"{sy} ({st} steps): {c}" for sy, st, c in capped)
                     + f" (the budget; {REPEATS} repetitions, 2 when one takes over 0.5 s).")
    capped = [f"{r.name}: {r.calls_apo}" for r in result.rows if r.calls_apo < result.calls]
    if capped:
        notes.append("apogen calls per repetition below the requested: " + ", ".join(capped) + ".")
    notes.append(
        "derive: 2-DOF, each kernel's assembly (series_kernel) inside "
        f"two_dof_kernels(Config().series, {DERIVE_TOL:g}), whose total with the series terms of every method and "
        f"order is the system's 'derive s'; CWH, lti_gain_kernel(inst, {DERIVE_TOL:g}) per instance of Config().lq. "
        "lower: apogen.emit.lower(kernel, 'double'); 'lower s' sums the rows. SymPy's cache is cleared first; the "
        "derivation code is the current derive/, which the manifest op counts may predate.")
    g = result.gen
    if g.ops_now:
        diff = [f"{r.name} ({r.ops} in the manifest, {g.ops_now[r.name]} lowered now)"
                for r in result.rows if r.name in g.ops_now and g.ops_now[r.name] != r.ops]
        if diff:
            notes.append("note: derive/ no longer gives the committed op counts for " + ", ".join(diff) + ".")
    if g.note:
        notes.append("note: " + g.note)
    unmatched_sc = [r.name for r in result.rows if not r.scipy_matched]
    unmatched_rk = [r.name for r in result.rows if not r.rk4_matched]
    if unmatched_sc:
        notes.append(f"scipy not matched: {', '.join(unmatched_sc)}.")
    if unmatched_rk:
        notes.append(f"C-RK4 not matched: {', '.join(unmatched_rk)}.")
    bad = [r.name for r in result.rows if r.rejected]
    if bad:
        notes.append(f"WARNING: the generated function rejected table inputs: {', '.join(bad)}")
    bad = sorted({r.system for r in result.rows if not r.rk4_direct_diff == 0.0})
    if bad:
        notes.append(f"WARNING: the timed RK4 function differs from its calibration pass for {', '.join(bad)}")
    by_why: dict[str, list[str]] = {}
    for name, why in result.skipped:
        by_why.setdefault(why, []).append(name)
    for why, names in by_why.items():
        notes.append(f"not benchmarked: {', '.join(names)}: {why}.")
    notes.append(f"total {result.seconds:.0f} s")
    return "\n".join(lines + notes)


def main(args) -> int:
    only = getattr(args, "only", None)
    only = [s.strip() for s in only.split(",") if s.strip()] if only else None
    try:
        result = run(calls=int(args.calls), only=only)
    except BenchError as exc:
        print(f"apogen bench: {exc}", file=sys.stderr)
        return 1
    print(format_table(result))
    return 0
