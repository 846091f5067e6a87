"""The problems of ``apogen bench --suite lq`` and their inputs: the 2-DOF example and the CWH
instances as differential Riccati equations, the stratified table of times to go the kernels and
the integrators are timed on, the tight reference S at the check points and the relative error
against it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from apogen.harness.bench.common import TABLE, BenchError

#: check points: the first CHECK entries of the table (a stratified subset of it)
CHECK = 16
#: calls are budget-limited in multiples of this: every block of BLOCK consecutive table entries
#: covers the horizon evenly, so a partial cycle of the table still samples all of it
BLOCK = 8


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
    block covers the horizon evenly (a timed batch is whole blocks), the first one with its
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
