"""The integrators of the DRE that ``apogen bench --suite lq`` sets against the generated kernels,
each searched for its cheapest setting within an accuracy target: ``scipy.integrate.solve_ivp``
(method and rtol ladder, timed in Python) and the driver program's fixed-step RK4 in C (step ladder).
"""
from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from apogen.harness.bench.lq_systems import BLOCK, CHECK, System, dre_rhs, rel_error

if TYPE_CHECKING:
    from apogen.harness.bench.lq_driver import Driver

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
