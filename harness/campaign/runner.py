"""Monte Carlo campaign infrastructure of dissertation section 8.1 (Tables 8-1, 8-2, Figure 8-2).

Sampling (our reading, docs/departures.md B1): the text writes ``r0 ~ N(0, 500 I)``,
``alpha0 ~ N(0, 0.1 I)`` and so on; we read the second argument as a *standard deviation* per
axis (``500 I`` as a covariance, i.e. 22 m per axis, could never meet ``||r0|| >= 250 m``):

* CWH: ``r0 ~ N(0, 500^2 I)`` m, ``v0 ~ N(0, I)`` m/s, redrawing ``r0`` until
  ``250 <= ||r0|| <= 1000`` m and ``||r0 - r_i|| >= 50`` m for the 14 obstacles ``OBSTACLES_14``
  (``v0`` is drawn once, after ``r0`` is accepted; it is unconstrained).
* SAA: ``alpha0 ~ N(0, 0.1^2 I)`` rad, ``alphadot0 ~ N(0, 0.1^2 I)`` rad/s,
  ``omega_t ~ N(0, 0.05^2 I)`` rad/s, each redrawn until ``0.1 <= ||alpha0|| <= 0.25``,
  ``||alphadot0|| <= 0.25`` and ``||omega_t|| <= 0.25`` (the text's second constraint prints
  ``||alpha0|| <= 0.25 rad/s``; the unit says it is the rate).

Each sample has its own generator: sample i of seed s uses
``np.random.SeedSequence(s).spawn(n)[i]``, which equals ``np.random.SeedSequence(s, spawn_key=(i,))``
(``sample_seed``), so a sample does not depend on n, on chunking or on which worker draws it.

Execution: ``run_campaign(fn, items, executor=...)`` maps a picklable top-level function (or an
instance of a top-level class such as ``McTask``) over the items in chunks. ``executor`` is
anything with ``submit(fn, *args)`` returning a future with ``.result()``:
``concurrent.futures.ProcessPoolExecutor`` / ``ThreadPoolExecutor`` (see ``local_executor``), or a
``dask.distributed.Client`` (same ``submit``/``result`` API; its futures are collected in input
order, which is also how results are always returned). Laws backed by cffi cannot be pickled:
the law factory must build them inside the worker (``McTask`` does).
"""
from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing
import os
from dataclasses import dataclass

import numpy as np

#: the 14 static obstacles of section 8.1, m
OBSTACLES_14 = np.array(
    [[500, 0, 0], [-500, 0, 0], [0, 500, 0], [0, -500, 0], [0, 0, 500], [0, 0, -500],
     [250, 250, 250], [250, -250, 250], [250, 250, -250], [250, -250, -250],
     [-250, 250, 250], [-250, -250, 250], [-250, 250, -250], [-250, -250, -250]], dtype=float)

CWH_R_STD, CWH_V_STD = 500.0, 1.0
CWH_R_MIN, CWH_R_MAX, CWH_OBS_CLEAR = 250.0, 1000.0, 50.0
SAA_ALPHA_STD, SAA_RATE_STD, SAA_OMEGA_STD = 0.1, 0.1, 0.05
SAA_ALPHA_MIN, SAA_ALPHA_MAX, SAA_RATE_MAX, SAA_OMEGA_MAX = 0.1, 0.25, 0.25, 0.25


# -- sampling --------------------------------------------------------------------------------
def sample_seed(seed: int, i: int) -> np.random.SeedSequence:
    """The seed sequence of sample i: ``SeedSequence(seed).spawn(n)[i]`` for any n > i."""
    return np.random.SeedSequence(seed, spawn_key=(int(i),))


def sample_rng(seed: int, i: int) -> np.random.Generator:
    return np.random.default_rng(sample_seed(seed, i))


def cwh_draw(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """One unconstrained CWH draw: r0 ~ N(0, 500^2 I) m, v0 ~ N(0, I) m/s."""
    return rng.normal(0.0, CWH_R_STD, 3), rng.normal(0.0, CWH_V_STD, 3)


def cwh_ok(r0, obstacles=OBSTACLES_14) -> bool:
    r = float(np.linalg.norm(r0))
    if not (CWH_R_MIN <= r <= CWH_R_MAX):
        return False
    return bool(np.min(np.linalg.norm(np.asarray(obstacles) - r0, axis=1)) >= CWH_OBS_CLEAR)


def cwh_from_rng(rng: np.random.Generator, obstacles=OBSTACLES_14) -> tuple[np.ndarray, np.ndarray]:
    """Rejection on r0, then v0 (independent, unconstrained)."""
    while True:
        r0 = rng.normal(0.0, CWH_R_STD, 3)
        if cwh_ok(r0, obstacles):
            return r0, rng.normal(0.0, CWH_V_STD, 3)


def cwh_sample(seed: int, i: int) -> dict:
    r0, v0 = cwh_from_rng(sample_rng(seed, i))
    return {"i": int(i), "x0": r0, "xd0": v0}


def saa_draw(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One unconstrained SAA draw: alpha0, alphadot0 ~ N(0, 0.1^2 I), omega_t ~ N(0, 0.05^2 I)."""
    return (rng.normal(0.0, SAA_ALPHA_STD, 3), rng.normal(0.0, SAA_RATE_STD, 3),
            rng.normal(0.0, SAA_OMEGA_STD, 3))


def _draw_until(rng, std, lo, hi):
    while True:
        v = rng.normal(0.0, std, 3)
        if lo <= float(np.linalg.norm(v)) <= hi:
            return v


def saa_from_rng(rng: np.random.Generator):
    a0 = _draw_until(rng, SAA_ALPHA_STD, SAA_ALPHA_MIN, SAA_ALPHA_MAX)
    ad0 = _draw_until(rng, SAA_RATE_STD, 0.0, SAA_RATE_MAX)
    wt = _draw_until(rng, SAA_OMEGA_STD, 0.0, SAA_OMEGA_MAX)
    return a0, ad0, wt


def saa_sample(seed: int, i: int) -> dict:
    a0, ad0, wt = saa_from_rng(sample_rng(seed, i))
    return {"i": int(i), "x0": a0, "xd0": ad0, "omega_t": wt}


def sample(model: str, seed: int, i: int) -> dict:
    return cwh_sample(seed, i) if model == "cwh" else saa_sample(seed, i)


def samples(model: str, seed: int, n: int) -> dict:
    """n samples as stacked arrays: {"x0": (n,3), "xd0": (n,3)[, "omega_t": (n,3)]}."""
    out: dict[str, list] = {}
    for i, ss in enumerate(np.random.SeedSequence(seed).spawn(n)):
        rng = np.random.default_rng(ss)
        if model == "cwh":
            vals = dict(zip(("x0", "xd0"), cwh_from_rng(rng)))
        else:
            vals = dict(zip(("x0", "xd0", "omega_t"), saa_from_rng(rng)))
        for k, v in vals.items():
            out.setdefault(k, []).append(v)
    return {k: np.array(v).reshape(n, 3) for k, v in out.items()} if n else {}


# -- the section 8.1 scenarios ---------------------------------------------------------------
#: Tables 8-1 / 8-2 (gains k, psi, sigma, N_i and the bounds are generation-time, in Config)
TABLE_8 = {
    "cwh": {"n": 0.0012, "T": 1000.0, "theta0": 0.002 * np.array([1, 0, 0, 1, 0, 1.0])},
    "saa": {"T": 5.0, "theta0": 0.002 * np.array([1, 0, 0, 1, 0, 1.0])},
}
#: control periods and run lengths (not in the dissertation: our choices, report them; the SAA
#: APF settling depends strongly on dt -- with the NumPy reference law one sample settles at
#: 9.5 s with dt = 0.5 s, 35.9 s with 0.1 s and not within 60 s with 0.01 s)
DEFAULT_DT = {"cwh": 1.0, "saa": 0.1}
DEFAULT_T_MAX = {"cwh": 6000.0, "saa": 60.0}


def table_scenario(model: str, method: str, smp: dict, *, dt: float | None = None,
                   t_max: float | None = None, stop_at_settle: bool = True, hit_radius: float = 10.0,
                   horizon: str = "fixed", t_floor: float = 0.0):
    """The closed-loop Scenario of section 8.1 for one sample (``sample(...)``)."""
    from apogen.harness.sim.closed_loop import Scenario

    p = TABLE_8[model]
    kw = dict(model=model, method=method, x0=smp["x0"], xd0=smp["xd0"],
              dt=DEFAULT_DT[model] if dt is None else dt,
              t_max=DEFAULT_T_MAX[model] if t_max is None else t_max,
              stop_at_settle=stop_at_settle, hit_radius=hit_radius, P=np.eye(3), horizon=horizon,
              t_floor=t_floor)
    if model == "cwh":
        kw.update(n=p["n"], obstacles=OBSTACLES_14)
    else:
        kw.update(omega_t=smp["omega_t"])
    if method == "aapf":
        kw.update(T=p["T"], theta0=p["theta0"])
    return Scenario(**kw)


def reference_law(model: str, method: str):
    """Picklable law factory: the NumPy reference ``apogen.harness.check.guidance_ref.NumpyLaw`` with the
    default ``Config().guidance[model]`` (and ``Config().saa.inertia``)."""
    from apogen.config import Config
    from apogen.harness.check.guidance_ref import NumpyLaw

    return NumpyLaw(model, method, Config().guidance[model])


@dataclass
class McTask:
    """Picklable per-sample job: ``McTask(...)(i)`` draws sample i, runs it and returns a small
    dict (sample, ``Result.summary()``, the two-burn cost at the run's settling time). The law
    factory must be picklable (a top-level function or class) and build the law in the worker.
    ``catch_errors``: a RuntimeError of the run is returned as ``{"error": msg}`` instead of
    stopping the campaign."""

    model: str
    method: str
    law_factory: object
    seed: int
    dt: float | None = None
    t_max: float | None = None
    stop_at_settle: bool = True
    hit_radius: float = 10.0
    catch_errors: bool = True
    J: object = None
    horizon: str = "fixed"
    t_floor: float = 0.0

    def __call__(self, i: int) -> dict:
        from apogen.harness.sim.closed_loop import coast_matrix, generated_stm, simulate

        smp = sample(self.model, self.seed, i)
        sc = table_scenario(self.model, self.method, smp, dt=self.dt, t_max=self.t_max,
                            stop_at_settle=self.stop_at_settle, hit_radius=self.hit_radius,
                            horizon=self.horizon, t_floor=self.t_floor)
        A = coast_matrix(self.model, n=sc.n, omega_t=sc.omega_t, J=self.J)
        out = {"i": int(i), "model": self.model, "method": self.method,
               **{k: np.asarray(v).tolist() for k, v in smp.items() if k != "i"}}
        try:
            phi, _ = generated_stm(self.model, sc.dt, n=sc.n, omega_t=sc.omega_t, J=self.J)
            res = simulate(self.law_factory, sc, phi)
        except RuntimeError as exc:
            if not self.catch_errors:
                raise
            out["error"] = str(exc)
            return out
        out.update(res.summary())
        out["two_burn_cost"] = two_burn_cost(A, res.settle_time, sc.x0, sc.xd0, sc.xf)
        return out


# -- two-burn reference ----------------------------------------------------------------------
def two_burn(A, T, x0, xd0, xf):
    """(dv_i, dv_f) of the fixed-time two-impulse transfer on the homogeneous coast
    xdot = A x (B-2 with q_t = 0): reach position xf at T and stop there. NaNs when T is None,
    not finite or <= 0, or Phi12(T) is near singular (cond > 1e6: transfer times near a multiple of pi/n, where the reference is meaningless)."""
    from scipy.linalg import expm

    nan = np.full(3, np.nan)
    if T is None or not np.isfinite(T) or T <= 0:
        return nan, nan.copy()
    Phi = expm(np.asarray(A, float) * float(T))
    P11, P12, P21, P22 = Phi[:3, :3], Phi[:3, 3:], Phi[3:, :3], Phi[3:, 3:]
    if np.linalg.cond(P12) > 1e6:
        return nan, nan.copy()
    x0, xd0, xf = (np.asarray(v, float).reshape(3) for v in (x0, xd0, xf))
    dv_i = np.linalg.solve(P12, xf - P11 @ x0) - xd0
    dv_f = -(P21 @ x0 + P22 @ (xd0 + dv_i))
    return dv_i, dv_f


def two_burn_cost(A, T, x0, xd0, xf, weight=None) -> float:
    """``||W dv_i||_1 + ||W dv_f||_1`` (W = ``weight``, default I). For CWH the cost is in m/s; for
    SAA the impulses are rate changes (rad/s) -- pass ``weight=J`` for the angular impulse
    (N m s) comparable with the torque effort less its compensation part."""
    dv_i, dv_f = two_burn(A, T, x0, xd0, xf)
    if weight is not None:
        W = np.asarray(weight, float)
        dv_i, dv_f = W @ dv_i, W @ dv_f
    return float(np.abs(dv_i).sum() + np.abs(dv_f).sum())


# -- execution -------------------------------------------------------------------------------
def _map_chunk(fn, chunk):
    """Top-level (picklable) helper: fn over one chunk."""
    return [fn(x) for x in chunk]


def single_thread_blas() -> None:
    """Limit BLAS/OpenMP to one thread in this process (for the rest of its life).

    A campaign runs many tiny matrix operations in each process; a multi-threaded BLAS then only
    spins its helper threads, which on a machine with as many processes as cores halves the
    throughput (measured: 100 CWH samples 2.7 s serial with one BLAS thread, 3.7 s without). A
    Dask user passes this as a worker setup function (``client.run(single_thread_blas)``)."""
    from threadpoolctl import threadpool_limits

    global _BLAS_LIMIT
    _BLAS_LIMIT = threadpool_limits(limits=1)


_BLAS_LIMIT = None


def local_executor(workers: int | None = None) -> cf.ProcessPoolExecutor:
    """A ProcessPoolExecutor with the 'fork' start method where available (cheap start-up; the
    workers inherit imported modules and built cffi libraries) and one BLAS thread per worker.
    workers default os.cpu_count()."""
    workers = workers or os.cpu_count() or 1
    ctx = multiprocessing.get_context("fork") if "fork" in multiprocessing.get_all_start_methods() else None
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=single_thread_blas)


def run_campaign(fn, items, executor=None, chunk_size: int | None = None, progress: bool = True,
                 desc: str = "samples") -> list:
    """``[fn(item) for item in items]``, in input order, optionally on an executor.

    ``executor``: None runs serially in this process; otherwise any object with
    ``submit(fn, *args) -> future`` where ``future.result()`` returns the value (or raises):
    concurrent.futures executors (collected with ``as_completed``, so the progress bar moves as
    chunks finish) or e.g. a ``dask.distributed.Client`` (collected in submission order).
    ``chunk_size`` items go to one task (default: about 100 chunks, at most 1000 items each).
    On an exception the not-yet-started concurrent.futures tasks are cancelled and it is
    re-raised. Progress (``apogen.progress``): a bar on a terminal, timestamped lines otherwise."""
    from apogen.progress import Progress

    items = list(items)
    n = len(items)
    if chunk_size is None:
        chunk_size = max(1, min(1000, math.ceil(n / 100)))
    chunk_size = max(1, int(chunk_size))
    chunks = [items[j:j + chunk_size] for j in range(0, n, chunk_size)]
    out: list = [None] * len(chunks)
    with Progress(quiet=not progress).task(desc, total=n) as bar:
        if executor is None:
            from threadpoolctl import threadpool_limits

            with threadpool_limits(limits=1):  # see single_thread_blas
                for j, ch in enumerate(chunks):
                    out[j] = _map_chunk(fn, ch)
                    bar.advance(n=len(ch))
        else:
            futures = [executor.submit(_map_chunk, fn, ch) for ch in chunks]
            if futures and all(isinstance(f, cf.Future) for f in futures):
                index = {f: j for j, f in enumerate(futures)}
                try:
                    for f in cf.as_completed(futures):
                        j = index[f]
                        out[j] = f.result()
                        bar.advance(n=len(chunks[j]))
                except BaseException:
                    for f in futures:
                        f.cancel()
                    raise
            else:
                for j, f in enumerate(futures):
                    out[j] = f.result()
                    bar.advance(n=len(chunks[j]))
    return [r for ch in out for r in ch]


# -- statistics and figures ------------------------------------------------------------------
def _clean(values) -> tuple[np.ndarray, int, int]:
    n_none = 0
    vals = []
    for v in values if values is not None else []:
        if v is None:
            n_none += 1
        else:
            vals.append(float(v))
    a = np.asarray(vals, float)
    nan = np.isnan(a)
    return a[~nan], n_none, int(nan.sum())


def summarize(values) -> dict:
    """n, mean, median, std (sample, ddof = 1), p5, p25, p75, p95, min, max of the values that
    are neither None nor NaN; ``n_none`` and ``n_nan`` count the others (e.g. runs that never
    settled), ``n_total`` all of them. Percentiles: numpy's default (linear) interpolation."""
    a, n_none, n_nan = _clean(values)
    out = {"n": int(a.size), "n_none": n_none, "n_nan": n_nan, "n_total": int(a.size) + n_none + n_nan}
    keys = ("mean", "median", "std", "p5", "p25", "p75", "p95", "min", "max")
    if a.size == 0:
        out.update({k: math.nan for k in keys})
        return out
    p5, p25, p50, p75, p95 = np.percentile(a, [5, 25, 50, 75, 95])
    out.update(mean=float(a.mean()), median=float(p50), std=float(a.std(ddof=1)) if a.size > 1 else math.nan,
               p5=float(p5), p25=float(p25), p75=float(p75), p95=float(p95),
               min=float(a.min()), max=float(a.max()))
    return out


PANELS = (("apf_cost", "APF cost"), ("aapf_cost", "AAPF cost"),
          ("apf_settle", "APF settle time (s)"), ("aapf_settle", "AAPF settle time (s)"))
COST_UNITS = {"cwh": "m/s", "saa": "N m s"}


def histograms(results: dict, path, *, bins: int = 30, title: str | None = None) -> str:
    """A PNG like Figure 8-2. ``results`` maps a model ("cwh", "saa", or any label) to a dict of
    arrays with the keys ``apf_cost, aapf_cost, apf_settle, aapf_settle`` (None/NaN dropped; a
    panel without values says "no data", with no axes); a dict with those keys directly is one
    unnamed model.
    Each model gets a 2x2 block: costs on the first row, settling times on the second, APF left,
    AAPF right; the panel title gives the mean and the number of samples shown."""
    from matplotlib.ticker import MaxNLocator

    from apogen.harness.sim.figures import new_figure

    if any(k in results for k, _ in PANELS):
        results = {"": results}
    models = list(results)
    fig = new_figure((9, 3.2 * 2 * len(models)))
    axes = fig.subplots(2 * len(models), 2, squeeze=False)
    for m, model in enumerate(models):
        data = results[model]
        for p, (key, label) in enumerate(PANELS):
            ax = axes[2 * m + p // 2][p % 2]
            a, _, _ = _clean(data.get(key, []))
            unit = COST_UNITS.get(model, "")
            xl = f"{label} ({unit})" if key.endswith("cost") and unit else label
            ax.set_xlabel(xl)
            ax.set_ylabel("samples (count)")
            name = f"{model.upper()} " if model else ""
            if a.size:
                ax.hist(a, bins=bins, color="tab:blue", edgecolor="black", linewidth=0.4)
                ax.yaxis.set_major_locator(MaxNLocator(integer=True))
                ax.set_title(f"{name}{label.split(' (')[0]}: mean {a.mean():.4g}, n = {a.size}", fontsize=9)
            else:
                ax.set_axis_off()
                ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", va="center")
                ax.set_title(f"{name}{label.split(' (')[0]}: no data", fontsize=9)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = os.fspath(path)
    fig.savefig(path, dpi=110)
    return path
