"""Golden vectors of the generated self-test (``apo_selftest``), computed at generation time.

A vector is one call of one generated function: its inputs (already rounded to the generated
precision), the state struct it starts from (stateful functions), the status it must return, the
outputs and the new state it must produce, and a tolerance per output. The expected values are
the kernel's own IR evaluated in 40-digit arithmetic (:func:`apogen.derive.evaluate.program`)
from the rounded inputs, never the C; the self-test therefore checks the compiled C (compiler,
flags, libm, FPU) against the formula it was generated from.

Points, per function (deterministic: the draws are seeded by the function's name):

- a few points spread over the certified envelope (``Arg.bound``, narrowed per element by the
  leading guards such as theta_min <= theta0 <= theta_max): uniform, log-uniform and unit-scale
  draws alternating with edge draws (about half of the elements at a range end, rounded inwards
  to the precision). A draw that breaks a leading condition on several inputs (``|n t| <= 1e4``,
  ``0 <= t_f - t <= 20``) is repaired by solving the condition for one input, at a value inside
  its interval (near an end for an edge draw). Inputs without a range (the guidance steps'
  states, goals and obstacles) are drawn at close range, like ``apogen validate`` draws them. A
  stateful step or horizon starts from the state its ``_init`` writes (evaluated in 40 digits,
  rounded) at a point of the init's envelope;
- one input per listed failure status found cheaply from an OK point: a NaN (ERR_NONFINITE), a
  value beyond a range or a matrix parameter negated (ERR_DOMAIN), dt = 0 (ERR_PERIOD), the
  position on the goal (HANDOVER), an exactly singular horizon (ERR_SINGULAR, where n T = 2 pi or
  theta_f - theta_0 = pi gives one), and the kernel's own ``witnesses``; a failure a draw
  happens to give is kept too. Statuses found no cheap way (ERR_RESULT, the SAA singular
  horizons) are left out.

Tolerance rule (normwise relative error per output array, max|C - ref| / max|ref|):

    tol = max(T, SAFETY * max(e_p, e_{p-2}))

``T`` is the accuracy the function is certified to (``Kernel.accuracy``, per registry entry:
double 1e-10 STM/TPBVP, 1e-9 LQ LTI gains, 1e-8 LQ series, 1e-12 guidance steps; float 1e-5),
``e_b`` the normwise error of the same IR evaluated in ``b``-bit binary arithmetic (every
operation rounded; p = 53 double, 24 float) against the 40-digit value at the same point: the
round-off that point's conditioning allows.
Points whose status differs between those evaluations (a guard or branch decided by rounding) or
whose tolerance exceeds ``CAP`` are not used. On a failure status the tolerance is 0: outputs
exactly zero, state bit for bit unchanged.

Everything here is plain data (JSON-able): the pipeline caches it with the lowered functions.
"""
from __future__ import annotations

import math
import zlib

import numpy as np

from apogen.derive.ir import STATUS, Kernel, Plan

DPS = 40
SAFETY = 16.0
#: an OK point is dropped when its tolerance would exceed this (it would test little)
CAP = {"double": 1e-7, "float": 1e-2}
#: the accuracy target of a kernel that carries none (``Kernel.accuracy``, set per registry entry)
DEFAULT_TARGET = {"double": 1e-10, "float": 1e-5}
#: OK points per function; fewer where the IR is large (more than LARGE_LETS named intermediates:
#: the AAPF steps, the SAA AAPF init and horizon)
POINTS, POINTS_LARGE = 4, 2
LARGE_LETS = 500
#: candidate draws per wanted point before giving up
ATTEMPTS = 8
MAX_FINITE = {"double": 1.7976931348623157e308, "float": 3.4028234663852886e38}
PREC = {"double": 53, "float": 24}
_NAMES = {i: n for i, (n, _) in enumerate(STATUS)}


def target(kernel: Kernel, precision: str) -> float:
    """The accuracy the kernel is certified to over its envelope (derive/registry.py ACCURACY)."""
    t = (getattr(kernel, "accuracy", None) or {}).get("target")
    return float(t) if t is not None else DEFAULT_TARGET[precision]


def rounded(x: float, precision: str) -> float:
    return float(np.float32(x)) if precision == "float" else float(x)


def _next(x: float, precision: str, direction: float) -> float:
    if precision == "float":
        return float(np.nextafter(np.float32(x), np.float32(direction)))
    return float(np.nextafter(x, direction))


def _inward(lo: float, hi: float, which: str, precision: str) -> float:
    """The range end ``which`` rounded to the precision, moved inside if rounding left it."""
    if which == "lo":
        r = rounded(lo, precision)
        while r < lo:
            r = _next(r, precision, math.inf)
        return r
    r = rounded(hi, precision)
    while r > hi:
        r = _next(r, precision, -math.inf)
    return r


def _n_lets(kernel: Kernel) -> int:
    return sum(len(getattr(s, "symbols", ())) for s in kernel.steps)


# -- draws ----------------------------------------------------------------------------------
def _draw(rng: np.random.Generator, bound, mode: str) -> float:
    """One element: ``mode`` uniform, log (log-uniform magnitude), unit (magnitude 0.1 to 300)."""
    if bound is None:
        return float(rng.choice([-1.0, 1.0]) * 10 ** rng.uniform(-1, 2.5))
    lo, hi = bound
    if mode == "uniform":
        return float(rng.uniform(lo, hi))
    if mode == "unit":
        sign = 1.0 if lo >= 0 else (-1.0 if hi <= 0 else float(rng.choice([-1.0, 1.0])))
        return float(np.clip(sign * 10 ** rng.uniform(-1, 2.5), lo, hi))
    # log-uniform magnitude over up to twelve decades below the largest one in range
    top = max(abs(lo), abs(hi))
    bottom = min(abs(lo), abs(hi)) if lo > 0 or hi < 0 else 0.0
    bottom = max(bottom, top * 1e-12)
    if top <= 0:
        return 0.0
    mag = 10 ** rng.uniform(math.log10(bottom), math.log10(top))
    if lo >= 0:
        return float(np.clip(mag, lo, hi))
    if hi <= 0:
        return float(np.clip(-mag, lo, hi))
    return float(np.clip(rng.choice([-1.0, 1.0]) * mag, lo, hi))


def _unit(rng) -> np.ndarray:
    d = rng.normal(size=3)
    return d / np.linalg.norm(d)


def _guidance(kernel: Kernel, rng) -> dict:
    """Close-range values of a guidance step's unbounded inputs (as apogen validate draws them)."""
    cwh = kernel.family == "guid_cwh"
    q = ("r", "v", "rf", "vf") if cwh else ("alpha", "rate", "alphaf", "ratef")
    x = _unit(rng) * (rng.uniform(50, 1000) if cwh else rng.uniform(0.02, 0.3))
    out = {q[0]: x, q[1]: rng.normal(scale=0.7 if cwh else 0.05, size=3),
           q[2]: rng.normal(scale=5.0 if cwh else 0.005, size=3),
           q[3]: rng.normal(scale=0.01 if cwh else 0.001, size=3),
           "dt": rng.uniform(0.2, 2.0) if cwh else rng.uniform(0.02, 0.2)}
    a = rng.normal(size=(3, 3))
    out["P"] = a @ a.T + 0.5 * np.eye(3)
    for arg in kernel.inputs:
        if arg.name == "obs":
            out["obs"] = x + rng.normal(scale=120.0, size=arg.shape)
        if arg.name == "obs_v":
            out["obs_v"] = rng.normal(scale=0.05, size=arg.shape)
    return {k: [float(v) for v in np.ravel(val)] for k, val in out.items()}


def _relations(kernel: Kernel) -> list:
    """The leading guards (the conditions on the inputs the C tests with their ranges) as
    relations ``h op c``, h an expression of the inputs, c a constant."""
    import sympy as sp

    from apogen.derive.evaluate import _leading_guards

    out = []
    for g in _leading_guards(kernel):
        terms, flat = [g.condition], []
        while terms:
            t = terms.pop()
            (terms.extend(t.args) if isinstance(t, sp.And) else flat.append(t))
        for t in reversed(flat):
            if isinstance(t, (sp.GreaterThan, sp.StrictGreaterThan, sp.LessThan, sp.StrictLessThan)):
                c, h = (t.lhs - t.rhs).as_coeff_Add()
                if not h.is_Number:
                    out.append((h, float(-c), isinstance(t, (sp.GreaterThan, sp.StrictGreaterThan))))
    return out


def element_ranges(kernel: Kernel) -> dict[str, list]:
    """input name -> the range of each element: the input's range, narrowed by the leading
    guards that compare one element with a constant (e.g. theta_min_i <= theta0_i <= theta_max_i)."""
    where = {s: (a.name, i) for a in kernel.inputs for i, s in enumerate(a.symbols())}
    out = {a.name: [list(a.bound) if a.bound is not None else None for _ in range(a.size)] for a in kernel.inputs}
    for h, c, lower in _relations(kernel):
        if h in where:
            name, i = where[h]
            r = out[name][i] or [-math.inf, math.inf]
            out[name][i] = [max(r[0], c), r[1]] if lower else [r[0], min(r[1], c)]
    return out


class _Conditions:
    """The leading relations on an expression of several inputs (|n t| <= 1e4, 0 <= t_f - t <= 20):
    a draw that breaks one is repaired by solving the expression for one input (the last one it
    reads), at a value inside the relation's interval (near an end for an edge draw)."""

    def __init__(self, kernel: Kernel):
        import sympy as sp

        where = {s: (a.name, i) for a in kernel.inputs for i, s in enumerate(a.symbols())}
        order = [s for a in kernel.inputs for s in a.symbols()]
        groups: dict = {}
        for h, c, lower in _relations(kernel):
            if h in where:
                continue
            r = groups.setdefault(h, [0.0 if isinstance(h, sp.Abs) else -math.inf, math.inf])
            if lower:
                r[0] = max(r[0], c)
            else:
                r[1] = min(r[1], c)
        self.items = []
        tau = sp.Symbol("apogen_tau", real=True)
        for h, (lo, hi) in groups.items():
            syms = sorted(h.free_symbols & set(where), key=order.index)
            if not syms or not lo <= hi:
                continue
            x = syms[-1]
            inner, signs = (h.args[0], (1.0, -1.0)) if isinstance(h, sp.Abs) else (h, (1.0,))
            sol = sp.solve(sp.Eq(inner, tau), x)
            if len(sol) != 1:
                continue
            rest = syms[:-1]
            self.items.append((sp.lambdify(syms, h, "math"),
                               sp.lambdify([tau, *rest], sol[0], "math"), lo, hi, signs,
                               [where[s] for s in syms], where[x]))

    def repair(self, pt: dict, rng, kind: str) -> dict:
        for h, solve, lo, hi, signs, at, target in self.items:
            vals = [pt[n][i] for n, i in at]
            inside = lo <= h(*vals) <= hi
            if inside and not (kind == "edge" and rng.uniform() < 0.5):
                continue
            if math.isfinite(lo) and math.isfinite(hi):
                w = hi - lo
                tau = (float(rng.choice([lo + 1e-4 * w, hi - 1e-4 * w])) if kind == "edge"
                       else float(rng.uniform(lo, hi)))
            elif math.isfinite(hi):
                sc = max(abs(hi), 1.0)
                tau = hi - sc * (1e-4 if kind == "edge" else 10 ** rng.uniform(-3, 0))
            elif math.isfinite(lo):
                sc = max(abs(lo), 1.0)
                tau = lo + sc * (1e-4 if kind == "edge" else 10 ** rng.uniform(-3, 0))
            else:
                continue
            try:
                v = float(solve(tau * float(rng.choice(signs)), *vals[:-1]))
            except (ZeroDivisionError, ValueError, OverflowError):
                continue
            if math.isfinite(v):
                pt[target[0]][target[1]] = v
        return pt


def _candidate(kernel: Kernel, rng, kind: str, ranges: dict, conds: _Conditions) -> dict:
    """Inputs of one draw: ``kind`` interior or edge (about half of the elements at a range end,
    or a condition near an end of its interval)."""
    guid = _guidance(kernel, rng) if kernel.family.startswith("guid_") else {}
    out = {}
    for a in kernel.inputs:
        if a.bound is None and a.name in guid:
            out[a.name] = guid[a.name]
            continue
        vals = []
        for r in ranges[a.name]:
            if kind == "edge" and r is not None and rng.uniform() < 0.5:
                vals.append(float(rng.choice(r)))
            else:
                vals.append(_draw(rng, r, str(rng.choice(["uniform", "log", "unit"]))))
        out[a.name] = vals
    return conds.repair(out, rng, kind)


def _round_inputs(kernel: Kernel, inputs: dict, precision: str) -> dict:
    """Every value rounded to the precision; a value inside its range stays inside (the ends are
    rounded inwards), one outside stays outside."""
    out = {}
    for a in kernel.inputs:
        vals = []
        for v in inputs[a.name]:
            r = rounded(v, precision)
            if a.bound is not None and a.bound[0] <= v <= a.bound[1]:
                r = min(max(r, _inward(*a.bound, "lo", precision)), _inward(*a.bound, "hi", precision))
            vals.append(r)
        out[a.name] = vals
    return out


# -- evaluation -----------------------------------------------------------------------------
def _round_up(x: float) -> float:
    """``x`` rounded up to two significant digits."""
    e = math.floor(math.log10(x)) - 1
    c = math.ceil(x / 10.0**e - 1e-9)
    r = float(f"{c}e{e}")
    return r if r >= x else float(f"{c + 1}e{e}")


def _fl(vals) -> list[float]:
    return [float(v) for v in vals]


def _err(got, ref) -> float:
    rmax = max((abs(float(r)) for r in ref), default=0.0)
    dmax = max((abs(float(g) - float(r)) for g, r in zip(got, ref)), default=0.0)
    if dmax == 0.0:
        return 0.0
    return math.inf if rmax == 0.0 else dmax / rmax


class _Golden:
    """One function's programs (40 digits and the precision's arithmetic share the lambdified IR)."""

    def __init__(self, kernel: Kernel, precision: str, prog=None):
        from apogen.derive.evaluate import program

        self.kernel, self.precision = kernel, precision
        self.prog = prog or program(kernel, DPS)
        self.p = PREC[precision]
        self.target = target(kernel, precision)
        self.maxf = MAX_FINITE[precision]

    def state_in(self, state: dict | None) -> dict | None:
        if state is None:
            return None
        return {m.name: [rounded(v, self.precision) for v in state[m.name]] for m in self.kernel.state.members}

    def evaluate(self, inputs: dict, state: dict | None, kind: str) -> dict | None:
        """The vector at these (rounded) inputs and state, or None when it is not robust."""
        k = self.kernel
        try:
            ref = self.prog(inputs, state, max_finite=self.maxf)
            emus = [self.prog(inputs, state, prec=b, max_finite=self.maxf) for b in (self.p, self.p - 2)]
        except (ZeroDivisionError, ValueError, OverflowError):
            return None
        if any(e.status != ref.status for e in emus):
            return None
        outs = {o.name: _fl(ref.outputs[o.name]) for o in k.outputs}
        st_out = None if ref.state is None else {m: _fl(v) for m, v in ref.state.items()}
        tols: dict[str, float] = {}
        if ref.status == 0:
            groups = [(o.name, ref.outputs[o.name], [e.outputs[o.name] for e in emus]) for o in k.outputs]
            if ref.state is not None:
                groups += [(m, ref.state[m], [e.state[m] for e in emus]) for m in ref.state]
            for name, r, es in groups:
                e = max(_err(x, r) for x in es)
                tol = max(self.target, SAFETY * e)
                if not tol <= CAP[self.precision]:
                    return None
                tols[name] = _round_up(tol) if tol > self.target else self.target
            if any(not math.isfinite(v) or abs(v) > self.maxf for vals in outs.values() for v in vals):
                return None
        else:
            tols = {o.name: 0.0 for o in k.outputs}
            if st_out is not None:
                tols.update({m: 0.0 for m in st_out})
        return {"kind": kind, "inputs": inputs, "state": state, "status": _NAMES[ref.status],
                "outputs": {n: [rounded(v, self.precision) for v in vals] for n, vals in outs.items()},
                "state_out": None if st_out is None else
                {n: [rounded(v, self.precision) for v in vals] for n, vals in st_out.items()},
                "tolerance": tols}


def _mutations(kernel: Kernel, base: dict, precision: str, state: dict | None = None) -> list[tuple[str, dict]]:
    """Cheap inputs for the failure statuses: (kind, inputs), derived from an OK point (and the
    state it was called with)."""
    out = []

    def with_(name, vals, kind):
        m = {a: list(v) for a, v in base.items()}
        m[name] = vals
        out.append((kind, m))
    if kernel.inputs:
        a = kernel.inputs[0]
        with_(a.name, [math.nan] + base[a.name][1:], f"NaN in {a.name}")
    for a in kernel.inputs:
        if a.bound is not None:
            lo, hi = a.bound
            up = rounded(hi + max(abs(hi), 1.0) * 1e-3, precision)
            down = rounded(lo - max(abs(lo), 1.0) * 1e-3, precision)
            with_(a.name, [up] + base[a.name][1:], f"{a.name} above its range")
            with_(a.name, [down] + base[a.name][1:], f"{a.name} below its range")
    for a in kernel.inputs:
        if not a.shape:
            with_(a.name, [0.0], f"{a.name} = 0")
    for a in kernel.inputs:
        if a.shape and a.bound is None and a.role == "parameter":
            with_(a.name, [-v for v in base[a.name]], f"-{a.name}")
    # the position on the goal (hand-over region)
    for a in kernel.inputs:
        goal = next((b for b in kernel.inputs if b.role == "target" and b.shape == a.shape
                     and b.name == a.name + "f"), None)
        if a.role == "state" and goal is not None:
            with_(a.name, list(base[goal.name]), f"{a.name} = {goal.name}")
    # exactly singular horizons: n T = 2 pi (n an input or a state member read), theta_f - theta_0 = pi
    scal = [a for a in kernel.inputs if not a.shape]
    rates = [(n.name, base[n.name][0]) for n in scal if n.role == "parameter"]
    if state is not None and kernel.state_reads:
        rates += [(m.name, state[m.name][0]) for m in kernel.state.members if not m.shape]
    for t in scal:
        if t.role != "time":
            continue
        for name, n in rates:
            if n > 0:
                with_(t.name, [rounded(2 * math.pi / n, precision)], f"{name} {t.name} = 2 pi")
        for t0 in scal:
            if t0 is not t and t0.role == "time" and kernel.inputs.index(t0) < kernel.inputs.index(t):
                # a span of pi: the out-of-plane entry of Phi12 vanishes (2 pi, rounded, may fall
                # past the envelope's one revolution)
                with_(t.name, [rounded(base[t0.name][0] + math.pi, precision)], f"{t.name} - {t0.name} = pi")
    return out


def _rng(kernel: Kernel, precision: str, salt: str = "") -> np.random.Generator:
    return np.random.default_rng(zlib.crc32(f"{kernel.name}/{precision}/{salt}".encode()))


def _init_states(init: _Golden, count: int) -> list[dict]:
    """States the init writes (40 digits, rounded) at points of its envelope."""
    rng = _rng(init.kernel, init.precision, "state")
    k = init.kernel
    zeros = {m.name: [0.0] * m.size for m in k.state.members}
    ranges, conds = element_ranges(k), _Conditions(k)
    states = []
    for i in range(count * ATTEMPTS):
        if len(states) >= count:
            break
        pt = _round_inputs(k, _candidate(k, rng, "interior", ranges, conds), init.precision)
        v = init.evaluate(pt, zeros, "init")
        if v is not None and v["status"] == "OK":
            states.append(v["state_out"])
    return states


def vectors(kernel: Kernel, precision: str, init: Kernel | None = None, statuses=None,
            programs: dict | None = None) -> list[dict]:
    """The golden vectors of one function (see the module docstring).

    ``init``: the kernel that writes the state a reading kernel starts from (the family's
    ``_init``). ``statuses``: the status names the lowered C can return (only those are looked
    for). ``programs``: a cache name -> evaluation program shared between calls."""
    programs = programs if programs is not None else {}

    def golden(k: Kernel) -> _Golden:
        if k.name not in programs:
            from apogen.derive.evaluate import program

            programs[k.name] = program(k, DPS)
        return _Golden(k, precision, programs[k.name])

    g = golden(kernel)
    # a plan's high-precision evaluation runs its interior-point iterations in mpmath (seconds)
    want = 1 if any(isinstance(s, Plan) for s in kernel.steps) else (
        POINTS_LARGE if _n_lets(kernel) > LARGE_LETS else POINTS)
    rng = _rng(kernel, precision)
    ranges, conds = element_ranges(kernel), _Conditions(kernel)
    allowed = set(statuses) if statuses is not None else {n for n, _ in STATUS}
    if kernel.state is not None and kernel.state_reads:
        if init is None:
            raise ValueError(f"{kernel.name} reads its state: the init kernel is needed")
        states = _init_states(golden(init), want) or []
        if not states:
            return []
    elif kernel.state is not None:
        # an init: the struct holds something else before (unchanged on failure)
        states = [{m.name: [0.25] * m.size for m in kernel.state.members}]
    else:
        states = [None]
    out: list[dict] = []
    base = None
    for i in range(want * ATTEMPTS):
        if sum(v["status"] == "OK" for v in out) >= want:
            break
        state = g.state_in(states[i % len(states)])
        kind = "edge" if i % 2 == 1 else "interior"
        pt = _round_inputs(kernel, _candidate(kernel, rng, kind, ranges, conds), precision)
        if g.prog.envelope(pt, state) != 0:
            continue
        v = g.evaluate(pt, state, kind)
        if v is None:
            continue
        if v["status"] == "OK":
            out.append(v)
            base = base or (pt, state)
        elif v["status"] in allowed and all(w["status"] != v["status"] for w in out):
            out.append(v)
    if base is None:
        # no success among the draws (a plan over the wide envelope is rarely feasible): a witness
        # that gives every input can be the success and the base of the mutations
        for name, w in getattr(kernel, "witnesses", {}).items():
            if kernel.state is None and all(a.name in w for a in kernel.inputs):
                pt = _round_inputs(kernel, {a.name: list(np.ravel(w[a.name])) for a in kernel.inputs}, precision)
                v = g.evaluate(pt, None, f"witness {name}")
                if v is not None and v["status"] == "OK":
                    out.append(v)
                    base = (pt, None)
                    break
    if base is None:
        return out
    have = {v["status"] for v in out}
    tries = list(_mutations(kernel, base[0], precision, base[1]))
    for name, w in getattr(kernel, "witnesses", {}).items():
        pt = _round_inputs(kernel, {a.name: list(np.ravel(w.get(a.name, base[0][a.name]))) for a in kernel.inputs},
                           precision)
        st = None if base[1] is None else {m: list(np.ravel(w.get(m, v))) for m, v in base[1].items()}
        tries.append((f"witness {name}", pt, st))
    for t in tries:
        kind, pt = t[0], t[1]
        st = g.state_in(t[2]) if len(t) > 2 else base[1]
        v = g.evaluate(pt, st, kind)
        if v is None or v["status"] not in allowed or v["status"] in have:
            continue
        # a witness may also be the success the random draws did not find (a feasible plan)
        if v["status"] != "OK" or kind.startswith("witness"):
            out.append(v)
            have.add(v["status"])
    return out


def entry_vectors(kernels: list[Kernel], precision: str, statuses: dict | None = None) -> dict[str, list[dict]]:
    """name -> golden vectors for the kernels of one registry entry (inits found by state type)."""
    inits = {k.state.type_name: k for k in kernels if k.state is not None and not k.state_reads}
    programs: dict = {}
    out = {}
    for k in kernels:
        init = inits.get(k.state.type_name) if (k.state is not None and k.state_reads) else None
        out[k.name] = vectors(k, precision, init, (statuses or {}).get(k.name), programs)
    return out


# -- the C of the self-test -----------------------------------------------------------------
def _literal(v: float, precision: str) -> str:
    """A C literal of the precision, exact for its value (NaN: the NAN macro of math.h)."""
    if math.isnan(v):
        return "NAN" if precision == "float" else "(double)NAN"
    text = repr(float(v)) if precision == "double" else f"{float(np.float32(v)):.9g}"
    mant, sep, exp = text.partition("e")
    if "." not in mant:
        mant += ".0"
    return mant + sep + exp + ("f" if precision == "float" else "")


def _size(arg: dict) -> int:
    n = 1
    for d in arg.get("shape") or []:
        n *= int(d)
    return n


TOLERANCE_RULE = ("normwise relative error per output array and per state member written, "
                  "max|C - ref| / max|ref| <= tol, every value finite; "
                  f"tol = max(T, {SAFETY:g} max(e_p, e_(p-2))): T the function's certified accuracy "
                  "(manifest: accuracy.target), e_b the error of the same IR in b-bit arithmetic "
                  "(p = 53 double, 24 float) against 40 digits at that point; on a failure status "
                  "tol = 0 (outputs zero, state unchanged), and the status must match")


def selftest_context(funcs: list, precision: str) -> dict:
    """What templates/selftest.{h,c}.j2 need: per function with vectors, its table (one row per
    vector: inputs, state before, expected outputs, expected state, tolerances), its statuses and
    the C lines of one check; and the manifest entry."""
    real = "double" if precision == "double" else "float"
    out, headers = [], []
    for f in funcs:
        vecs = f.goldens or []
        if not vecs:
            continue
        tag = "selftest_" + f.name[len("apo_"):]
        members = (f.state or {}).get("members") or []
        off = 0

        def take(n: int) -> int:
            nonlocal off
            at, off = off, off + n
            return at
        in_at = {a["name"]: take(a["size"]) for a in f.inputs}
        st_at = {m["name"]: take(_size(m)) for m in members}
        out_at = {a["name"]: take(a["size"]) for a in f.outputs}
        new_at = {m["name"]: take(_size(m)) for m in members}
        tol_at = {a["name"]: take(1) for a in f.outputs}
        tol_at.update({f"state.{m['name']}": take(1) for m in members})
        width = off
        # one row's layout, for the comment
        cols = ([f"{a['name']}[{a['size']}]" for a in f.inputs] + [f"state.{m['name']}" for m in members]
                + [f"expected {a['name']}[{a['size']}]" for a in f.outputs]
                + [f"expected state.{m['name']}" for m in members] + ["tolerances"])
        rows = []
        for v in vecs:
            row = [0.0] * width
            for a in f.inputs:
                row[in_at[a["name"]]:in_at[a["name"]] + a["size"]] = v["inputs"][a["name"]]
            for m in members:
                n = m["name"]
                row[st_at[n]:st_at[n] + _size(m)] = v["state"][n]
                row[new_at[n]:new_at[n] + _size(m)] = v["state_out"][n]
            for a in f.outputs:
                row[out_at[a["name"]]:out_at[a["name"]] + a["size"]] = v["outputs"][a["name"]]
                row[tol_at[a["name"]]] = v["tolerance"][a["name"]]
            for m in members:
                row[tol_at[f"state.{m['name']}"]] = v["tolerance"][m["name"]]
            lits = [_literal(x, precision) for x in row]
            rows.append([", ".join(lits[i:i + 6]) for i in range(0, len(lits), 6)])
        lines = [f"{real} out_{a['name']}[{a['size']}];" for a in f.outputs]
        if f.state is not None:
            lines.append(f"{f.state['c_type']} state;")
        lines += ["int status;", "int ok;"]
        for m in members:
            n, at = m["name"], st_at[m["name"]]
            if _size(m) == 1 and not m.get("shape"):
                lines.append(f"state.{n} = x[{at}];")
            else:
                lines += [f"state.{n}[{i}] = x[{at + i}];" for i in range(_size(m))]
        args = ["&state"] if f.state is not None else []
        for a in f.inputs:
            args.append(f"x[{in_at[a['name']]}]" if not a["shape"] else f"&x[{in_at[a['name']]}]")
        args += [f"out_{a['name']}" for a in f.outputs]
        lines.append(f"status = {f.name}({', '.join(args)});")
        checks = ["status != expected[v]"]
        for a in f.outputs:
            n = a["name"]
            checks.append(f"within(out_{n}, &x[{out_at[n]}], {a['size']}, x[{tol_at[n]}]) == 0")
        for m in members:
            n = m["name"]
            ptr = f"&state.{n}" if not m.get("shape") else f"state.{n}"
            checks.append(f"within({ptr}, &x[{new_at[n]}], {_size(m)}, x[{tol_at['state.' + n]}]) == 0")
        lines.append("ok = 1;")
        for c in checks:
            lines += [f"if ({c}) {{", "    ok = 0;", "}"]
        kinds: dict[str, int] = {}
        for v in vecs:
            kinds["APO_" + v["status"]] = kinds.get("APO_" + v["status"], 0) + 1
        if f.manifest["header"] not in headers:
            headers.append(f.manifest["header"])
        out.append({"name": f.name, "tag": tag, "count": len(vecs), "width": width, "rows": rows,
                    "statuses": ["APO_" + v["status"] for v in vecs], "lines": lines, "layout": ", ".join(cols),
                    "by_status": kinds, "summary": ", ".join(f"{n} {k}" for k, n in kinds.items())})
    total = sum(f["count"] for f in out)
    return {"functions": out, "headers": headers, "total": total, "rule": TOLERANCE_RULE,
            "manifest": {"header": "apo_selftest.h", "source": "apo_selftest.c",
                         "c_signature": "int apo_selftest(void);",
                         "returns": "the number of failed checks (0: every vector passed)",
                         "checks": total, "vectors": {f["name"]: f["by_status"] for f in out},
                         "reference": f"the kernels' IR in {DPS}-digit arithmetic (apogen.goldens)",
                         "tolerance": TOLERANCE_RULE}}
