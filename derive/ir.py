"""Language-neutral description of a kernel: what the derivations hand to the emitter.

A kernel is a straight-line program over SymPy expressions: named inputs, a sequence of
steps (intermediate definitions and guards), and outputs. Nothing here knows about C; the
emitter lowers it (common-subexpression elimination, printing, op counting).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Sequence

import sympy as sp

#: Status codes every kernel may return, in order (value = index). The name is the suffix
#: of the C macro (APO_OK, APO_ERR_NONFINITE, ...); the text documents it.
STATUS = (
    ("OK", "success; outputs are valid"),
    ("ERR_NONFINITE", "an input is NaN or infinite"),
    ("ERR_DOMAIN", "a parameter is outside its domain or certified envelope (e.g. n <= 0, e > e_max)"),
    ("ERR_SINGULAR", "a matrix to invert is singular or too ill-conditioned (e.g. Phi12(T))"),
    ("ERR_RESULT", "the result is not finite (overflow for the given arguments)"),
    ("ERR_PERIOD", "the control period is not positive"),
    ("HANDOVER", "outside the law's region (AAPF: (Y+Z) near rank loss close to the goal); hand over"),
    ("NO_PLAN", "no certified plan: the goal cannot be reached at the arrival time within the thrust bounds, or the "
     "fixed iterations did not certify the plan; outputs zeroed (coast)"),
)
STATUS_CODES = {name: i for i, (name, _) in enumerate(STATUS)}


@dataclass(frozen=True)
class Arg:
    """A scalar or row-major array argument."""

    name: str
    shape: tuple[int, ...]  # () for a scalar
    units: str
    doc: str
    role: str = "input"  # parameter | time | state | target | output
    #: the certified envelope of every element, (lo, hi) closed, or None (any finite value);
    #: the generated C rejects a value outside it (APO_ERR_DOMAIN; NaN and inf: APO_ERR_NONFINITE)
    bound: tuple[float, float] | None = None

    @property
    def size(self) -> int:
        n = 1
        for d in self.shape:
            n *= d
        return n

    def symbols(self) -> list[sp.Symbol]:
        """One real symbol per element, row-major (``r0_0``, ``phi_1_2``, ...)."""
        if not self.shape:
            return [sp.Symbol(self.name, real=True)]
        idx = [()]
        for d in self.shape:
            idx = [i + (k,) for i in idx for k in range(d)]
        return [sp.Symbol(self.name + "_" + "_".join(map(str, i)), real=True) for i in idx]

    def matrix(self) -> sp.Matrix:
        """The element symbols as a column (1-D) or a matrix (2-D)."""
        syms = self.symbols()
        if len(self.shape) == 2:
            return sp.Matrix(self.shape[0], self.shape[1], syms)
        return sp.Matrix(syms)


@dataclass(frozen=True)
class Let:
    """Named intermediates: ``symbols[i] = exprs[i]``, in order."""

    symbols: tuple[sp.Symbol, ...]
    exprs: tuple[sp.Expr, ...]
    doc: str = ""


@dataclass(frozen=True)
class Guard:
    """``condition`` must hold, otherwise the kernel returns ``status`` (outputs zeroed)."""

    condition: sp.Basic
    status: str
    doc: str


@dataclass(frozen=True)
class Solve:
    """``x = a^-1 b`` (a: n x n, b: n x m, x: n*m symbols row-major) at a fixed cost.

    Lowered to Gaussian elimination with partial pivoting; fails with ``status`` when the
    smallest pivot is below ``tol`` times the largest (a cheap conditioning test).
    """

    a: sp.Matrix
    b: sp.Matrix
    x: tuple[sp.Symbol, ...]
    tol: float
    doc: str
    status: str = "ERR_SINGULAR"
    #: False when the pivot test cannot fail over the envelope (derive/certify.py): no branch
    checked: bool = True
    #: True when, moreover, the pivots in the natural order (no row exchanges) are certified: the
    #: emitter writes the elimination out as straight-line code (derive/linalg.py elimination_steps)
    unrolled: bool = False


@dataclass(frozen=True)
class Plan:
    """A bounded-thrust minimum-fuel plan of a linear model, at a fixed cost.

    The control is held on each of ``intervals`` equal intervals of length ``h`` (at most
    ``nodes``; the rest of the fixed-size arrays is masked), the first starting now; the plan
    reaches ``xf`` after ``intervals * h`` from ``x0``. Interval ``k`` counted back from arrival
    moves the arrival state by ``phi^k gamma`` per unit of held-input velocity change. With
    ``lower <= u_i <= upper`` per input axis, the plan minimises ``sum h |u_i|``, a linear
    programme; it is solved by a primal-dual interior-point method (Mehrotra's predictor-
    corrector) with ``iterations`` iterations, no test of convergence between them. After them
    the plan is certified: the terminal residual is within ``tol_residual`` and a dual bound
    (weak duality, from the final multipliers) puts the plan's velocity change within the
    returned gap of the optimum, itself within ``tol_gap``; otherwise the step fails with
    ``status``. ``scale`` weights the rows (the position rows by 1 / horizon) so that the 6 x 6
    normal equations are conditioned alike in every unit system.

    ``x`` receives the first interval's held input per axis, the plan's velocity change and the
    certified gap (both in the units of ``h`` times the input), and the second interval's input.

    With ``keepout_intervals`` W > 0 the plan also keeps out of an obstacle's sphere along its
    first W intervals, between nodes as well as at them (derive/plan_solver.py ``_keepout_rows``):
    ``ko_rel0`` the state relative to the obstacle now, ``ko_normals`` (W x 3) one unit normal per
    interval, ``ko_rhs`` (W) the least distance along it (the radius and the inter-node margin),
    ``ko_slack`` a bound on the rows' slacks, ``ko_weight`` the rows' weight and ``ko_on`` (> 0, or
    the plan is refused)."""

    phi: sp.Matrix  # n x n: the state transition over one interval
    gamma: sp.Matrix  # n x m: the held-input response over one interval, per unit of h u
    x0: sp.Matrix  # n: the state now
    xf: sp.Matrix  # n: the state at arrival
    h: sp.Expr  # the interval length
    intervals: sp.Expr  # the active intervals, an integer value in [2, nodes]
    upper: sp.Matrix  # m: the input's upper bounds (>= 0)
    lower: sp.Matrix  # m: the input's lower bounds (<= 0)
    scale: sp.Matrix  # n: row weights (> 0)
    nodes: int
    iterations: int
    tol_residual: float
    tol_gap: float
    #: the absolute floor of the gap test, in units of h times the largest bound
    gap_floor: float
    #: the barrier parameter's floor, relative to its start
    mu_floor: float
    #: the reported gap's allowance for the rounding of the programme's data, relative to the plan's
    #: velocity change (the columns and the drift are up to ``nodes`` products by ``phi``)
    gap_rounding: float
    #: the normal equations' diagonal is raised by this fraction of itself before the factorisation
    regularization: float
    #: 2 m + 2 results: the first input, the plan's velocity change, the gap, the second input
    x: tuple[sp.Symbol, ...]
    doc: str
    status: str = "NO_PLAN"
    keepout_intervals: int = 0
    ko_rel0: sp.Matrix | None = None
    ko_normals: sp.Matrix | None = None
    ko_rhs: sp.Matrix | None = None
    ko_slack: sp.Expr | None = None
    ko_weight: sp.Expr | None = None
    ko_on: sp.Expr | None = None

    #: the operands in the order of the solver's arguments (the keep-out ones with keepout_intervals > 0)
    OPERANDS = ("phi", "gamma", "x0", "xf", "h", "intervals", "upper", "lower", "scale")
    KEEPOUT_OPERANDS = ("ko_rel0", "ko_normals", "ko_rhs", "ko_slack", "ko_weight", "ko_on")

    def operand_names(self) -> tuple[str, ...]:
        return self.OPERANDS + (self.KEEPOUT_OPERANDS if self.keepout_intervals else ())

    def operands(self) -> list[tuple[str, list]]:
        """(name, entries row-major) of every operand, in the solver's argument order."""
        out = []
        for name in self.operand_names():
            v = getattr(self, name)
            out.append((name, list(v) if isinstance(v, sp.MatrixBase) else [v]))
        return out

    def replace_operands(self, f) -> "Plan":
        """This step with ``f`` applied to every operand entry."""
        new = {}
        for name in self.operand_names():
            v = getattr(self, name)
            new[name] = v.applyfunc(f) if isinstance(v, sp.MatrixBase) else f(sp.sympify(v))
        return dataclasses.replace(self, **new)


Step = Let | Guard | Solve | Plan


@dataclass(frozen=True)
class State:
    """What persists between calls of a method: a struct type and its members (with units)."""

    type_name: str  # without the prefix, e.g. "cwh_aapf_state"
    doc: str
    members: tuple[Arg, ...]

    def symbol_map(self) -> dict[sp.Symbol, tuple[Arg, int]]:
        return {s: (m, i) for m in self.members for i, s in enumerate(m.symbols())}

    def matrix(self, name: str) -> sp.Matrix:
        return next(m for m in self.members if m.name == name).matrix()


def solve(name: str, a: sp.Matrix, b: sp.Matrix, tol: float, doc: str) -> tuple[Solve, sp.Matrix]:
    """A :class:`Solve` step and the matrix of its result symbols ``name_i_j``."""
    syms = [sp.Symbol(f"{name}_{i}_{j}", real=True) for i in range(b.rows) for j in range(b.cols)]
    return Solve(sp.Matrix(a), sp.Matrix(b), tuple(syms), tol, doc), sp.Matrix(b.rows, b.cols, syms)


def components(n: int, linked) -> list[list[int]]:
    """The connected components of the graph on 0..n-1 with an edge where ``linked(i, j)``
    (i < j), each sorted, in the order of their smallest node."""
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            if linked(i, j):
                parent[find(i)] = find(j)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return sorted(groups.values())


def solve_blocks(name: str, a: sp.Matrix, b: sp.Matrix, tol: float, doc: str) -> tuple[list[Solve], sp.Matrix]:
    """``x = a^-1 b`` as one :class:`Solve` per block of ``a``: the connected components of its
    structural non-zeros (row i and column j joined where ``a[i, j]`` is not identically zero).
    A block's rows hold the equations of its columns' unknowns only, so ``x`` restricted to those
    columns is the block's inverse times ``b``'s rows of the block, and is zero in the columns of
    ``b`` those rows do not touch. The result symbols are ``name<k>_i_j`` of block k (local
    indices); the returned matrix has them in place and zeros elsewhere. One block: :func:`solve`."""
    n, m = a.rows, b.cols
    # nodes 0..n-1 are the rows, n..2n-1 the columns
    comps = components(2 * n, lambda i, j: i < n <= j and a[i, j - n] != 0)
    blocks = sorted((([i for i in c if i < n], [j - n for j in c if j >= n]) for c in comps),
                    key=lambda rc: rc[1][0] if rc[1] else n)
    if len(blocks) == 1 or any(len(r) != len(c) for r, c in blocks):
        st, x = solve(name, a, b, tol, doc)
        return [st], x
    x = sp.zeros(n, m)
    steps = []
    for k, (rows, cols) in enumerate(blocks):
        rhs = [j for j in range(m) if any(b[i, j] != 0 for i in rows)]
        if not rhs:
            continue
        sub_a = sp.Matrix([[a[i, j] for j in cols] for i in rows])
        sub_b = sp.Matrix([[b[i, j] for j in rhs] for i in rows])
        st, xs = solve(f"{name}{k}", sub_a, sub_b, tol, f"{doc}: block {k + 1} of {len(blocks)}, "
                       f"unknowns {cols} x columns {rhs}")
        steps.append(st)
        for p, c in enumerate(cols):
            for q, j in enumerate(rhs):
                x[c, j] = xs[p, q]
    return steps, x


@dataclass
class Kernel:
    """One generated function."""

    name: str  # without the prefix, e.g. "cwh_stm"
    family: str  # the source file it goes into, e.g. "cwh"
    summary: str
    inputs: Sequence[Arg]
    outputs: Sequence[Arg]
    steps: Sequence[Step]
    results: dict[str, sp.Matrix]  # output name -> expressions (flattened row-major)
    equations: Sequence[str]  # dissertation equation numbers and docs/ references
    generation_parameters: dict[str, object] = field(default_factory=dict)
    notes: Sequence[str] = ()
    #: persistent state (a C struct passed by pointer as the first argument), or None
    state: "State | None" = None
    #: whether the kernel reads the state (a step) or only writes it (an init)
    state_reads: bool = False
    #: member name -> new values, written only when the kernel succeeds
    state_results: dict[str, sp.Matrix] = field(default_factory=dict)
    #: whether the C tests its outputs for overflow (APO_ERR_RESULT); None: when an input or a
    #: state member read carries no bound. Otherwise finite outputs follow from the bounded
    #: envelope of the inputs (and the guards of every division)
    result_check: bool | None = None
    #: inputs (name -> values, state members included) that make the kernel return a status no
    #: input bound or NaN produces (e.g. a singular horizon: ERR_SINGULAR); the tests and the
    #: self-test call the C with them. A witness that gives every input may also be a success
    #: where random draws over the envelope rarely succeed (a feasible plan)
    witnesses: dict[str, dict[str, object]] = field(default_factory=dict)
    #: the accuracy certified over the envelope: metric, target, reference (derive/registry.py)
    accuracy: dict = field(default_factory=dict)

    @property
    def checks_result(self) -> bool:
        if self.result_check is not None:
            return bool(self.result_check)
        return bool(self.state_reads) or any(a.bound is None for a in self.inputs)

    def __post_init__(self) -> None:
        names = [a.name for a in list(self.inputs) + list(self.outputs)]
        if self.state is not None:
            members = {m.name: m for m in self.state.members}
            for k, v in self.state_results.items():
                if k not in members or len(v) != members[k].size:
                    raise ValueError(f"{self.name}: bad state result {k}")
            if not self.state_reads and set(self.state_results) != set(members):
                raise ValueError(f"{self.name}: a kernel that does not read the state must set all of it")
        if len(set(names)) != len(names):
            raise ValueError(f"{self.name}: duplicate argument names {names}")
        for out in self.outputs:
            if out.name not in self.results:
                raise ValueError(f"{self.name}: no result for output {out.name}")
            if len(self.results[out.name]) != out.size:
                raise ValueError(f"{self.name}: result {out.name} has the wrong size")
        for step in self.steps:
            if isinstance(step, (Guard, Solve, Plan)) and step.status not in STATUS_CODES:
                raise ValueError(f"{self.name}: unknown status {step.status}")


def let(pairs: Sequence[tuple[sp.Symbol, sp.Expr]], doc: str = "") -> Let:
    """A :class:`Let` from ``(symbol, expression)`` pairs."""
    return Let(tuple(p[0] for p in pairs), tuple(sp.sympify(p[1]) for p in pairs), doc)


def let_matrix(name: str, m: sp.Matrix, doc: str = "") -> tuple[Let, sp.Matrix]:
    """Name every non-constant entry of ``m`` (``name_i_j``); return the step and the matrix.

    Constant entries (zeros above all) stay literal in the returned matrix, so that products
    with it simplify before any code is emitted.
    """
    pairs, entries = [], []
    for i in range(m.rows):
        for j in range(m.cols):
            v = sp.sympify(m[i, j])
            if v.is_Number:
                entries.append(v)
            else:
                s = sp.Symbol(f"{name}_{i}_{j}", real=True)
                pairs.append((s, v))
                entries.append(s)
    return let(pairs, doc), sp.Matrix(m.rows, m.cols, entries)
