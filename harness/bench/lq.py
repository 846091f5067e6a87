"""``apogen bench --suite lq``: the generated Riccati kernels against integrating the DRE.

For every generated LQ kernel of the 2-DOF example (Table 7-1: A(t) = [[0, 1], [sin t, 0]],
B = [0; 1], Q = R = S_f = I, t_f = 20 s; Picard and homotopy series S^(k)(t), one function per
order) and of the CWH finite-horizon gains (``apo_lq_<instance>_gain(tau)``), one run prints:

1. ns per call of the generated C (gcc -O2), inputs cycled from a table of valid times, timed by
   the shared scheme of :mod:`apogen.harness.bench.common` (per system, its kernels and its RK4
   steps interleaved in short batches), with the manifest op counts and the instructions per call;
2. the alternatives that give the same S(t) at the same accuracy: (a) ``scipy.integrate.solve_ivp``
   of the differential Riccati equation from t_f back to t, timed in Python per evaluation, with
   the method and tolerance that reach the generated kernel's accuracy fastest; (b) fixed-step RK4
   of the DRE in C, in the benchmark's own driver program next to the generated functions, with
   the largest step that reaches the same accuracy;
3. the generator's time: the derivation (``derive.lq_kernels``) and the lowering to C
   (``apogen.emit.lower``) per system and kernel.

Accuracy is judged on the first ``CHECK`` entries of the input table (a stratified subset, see
:func:`apogen.harness.bench.lq_systems.time_table`) against a tight reference: S* of a DOP853
integration at rtol = atol = 1e-13 for the 2-DOF example, the exact propagation of the Hamiltonian
in short steps of ``scipy.linalg.expm`` for the CWH instances. The generated S's own error against
that reference is the target the integrators must reach (not below ``MATCH_FLOOR``).

This module times the generator, runs the whole benchmark and prints its table; the problems and
their inputs are in ``lq_systems``, the C driver program in ``lq_driver``, the solve_ivp and RK4
searches in ``lq_alternatives``.
"""
from __future__ import annotations

import json
import math
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from apogen.harness.bench.common import (BATCH_S, CFLAGS, TABLE, WALL_S, BenchError, Counts, count_instructions,
                                        counter_note, fmt_count, scheme_note)
from apogen.derive import envelope
from apogen.harness.bench.kernels import _progress
from apogen.harness.bench.lq_alternatives import (PY_REPEATS, RK4_MAX_CALL_S, RK4_MAX_STEPS, SCIPY_MAX_CALL_S,
                                                  SCIPY_METHODS, Rk4Config, ScipyConfig, pick_rk4, pick_scipy,
                                                  retime_scipy, rk4_ladder, scipy_ladder)
from apogen.harness.bench.lq_driver import Driver
from apogen.harness.bench.lq_systems import (BLOCK, CHECK, System, kernel_inputs, reference, rel_error, systems_of,
                                             time_table)
from apogen.harness.build.library import generated_dir

FAMILIES = ("lq_two_dof", "lq_cwh")
#: accuracy targets below this (relative) are raised to it: the generated CWH gains are at the
#: reference's own level (~1e-15), which double-precision integrations of the DRE reach, if at
#: all, only at many times their cost at 1e-13 (so the comparison is conservative there)
MATCH_FLOOR = 1e-13
#: an RK4 step whose block of BLOCK calls takes longer than this is timed in a group of its own
SLOW_BATCH_S = 0.05
#: tolerance of the derivations' linear solves (registry LQ_TOL, double)
DERIVE_TOL = 1e-13
SEED = 2011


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

    2-DOF: ``two_dof_kernels(Config().series, 1e-13, ...)`` as a whole (it derives every method and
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
                ks = lq_kernels.two_dof_kernels(cfg.series, DERIVE_TOL, envelope.SERIES_TIME_S["double"],
                                                envelope.SERIES_SPAN_S)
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
    calls_apo: int = 0  # calls per batch
    median_apo: float = math.nan
    rounds: int = 0
    instr_apo: float | None = None  # instructions per call
    scipy: ScipyConfig | None = None
    scipy_matched: bool = False
    ns_scipy: float = math.nan  # Python, ns per evaluation
    rk4: Rk4Config | None = None
    rk4_matched: bool = False
    ns_rk4: float = math.nan
    calls_rk4: int = 0  # calls per batch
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
    calls: int | None  # cap on the calls per job (None: the wall time decides)
    seconds: float
    skipped: list[tuple[str, str]] = field(default_factory=list)
    wall_s: float = WALL_S  # per kernel
    counts: Counts = field(default_factory=lambda: Counts({}, "", "not counted"))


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


def run(calls: int | None = None, only: list[str] | None = None, gen_dir: Path | None = None,
        work_dir: Path | None = None, generator: bool = True, seconds: float = WALL_S, icount: str = "auto",
        batch_s: float = BATCH_S) -> Result:
    """Time the selected LQ kernels and their alternatives; see the module docstring.

    ``calls``: at most this many calls per job (default: the wall time decides); ``seconds``:
    wall time of the interleaved rounds per kernel; ``icount``: the instruction counter.
    """
    t_start = time.perf_counter()
    if calls is not None and calls < 1:
        raise BenchError("--calls must be positive")
    tmp_ctx = tempfile.TemporaryDirectory(prefix="apogen-bench-lq-") if work_dir is None else None
    tmp = Path(tmp_ctx.name) if tmp_ctx else Path(work_dir)
    try:
        manifest = _snapshot(generated_dir(gen_dir).resolve(), tmp / "gen")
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

        # the C timing run: per system, its kernels and its distinct RK4 steps interleaved; an RK4
        # step whose block of calls takes over SLOW_BATCH_S apart, with at least 2 rounds
        groups: list[tuple[str, int, list[str]]] = []
        rk_jobs: dict[tuple[str, float], str] = {}
        for s in systems:
            fast, slow = [f"a:{k}" for k in s.kernels], []
            for k in s.kernels:
                c = rows[k].rk4
                if (s.name, c.h) not in rk_jobs:
                    rk_jobs[(s.name, c.h)] = job = f"r:{s.name}:{c.h!r}"
                    (slow if c.ns_per_call * BLOCK * 1e-9 > SLOW_BATCH_S else fast).append(job)
            groups.append((s.name, 0, fast))
            groups += [(f"{s.name}_slow_rk4", 2, [j]) for j in slow]
        _say(t_start, f"timing {len(jobs_of(groups))} jobs in C ({seconds:g} s per kernel, interleaved per system)")
        times = drv.time(groups, seconds, calls, batch_s)
        for s in systems:
            for k in s.kernels:
                t = times[f"a:{k}"]
                rows[k].ns_apo, rows[k].calls_apo, rows[k].median_apo, rows[k].rounds = t.ns, t.batch, t.median, t.rounds
                t = times[rk_jobs[(s.name, rows[k].rk4.h)]]
                rows[k].ns_rk4, rows[k].calls_rk4 = t.ns, t.batch
        if icount != "none":
            _say(t_start, "counting the kernels' instructions")
        kgroups = [(s.name, 0, [f"a:{k}" for k in s.kernels]) for s in systems]
        counts = count_instructions(drv.exe, ["icount", *drv.groups(kgroups)], ["count", *drv.groups(kgroups)],
                                    {(s.name, f"a:{k}"): (f"apo_{k}", 1) for s in systems for k in s.kernels},
                                    icount, cwd=tmp)
        for s in systems:
            for k in s.kernels:
                rows[k].instr_apo = counts.per_call.get((s.name, f"a:{k}"))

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
                  time.perf_counter() - t_start, skipped, seconds, counts)


def jobs_of(groups: list[tuple[str, int, list[str]]]) -> list[str]:
    return [j for _, _, jobs in groups for j in jobs]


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
    head = (f"{'kernel':<{w}}{'ops':>6}{'instr':>9}{'apogen':>9}{'scipy':>10}{'C-RK4':>10}{'sci/apo':>11}{'rk4/apo':>11}"
            f"{'err apo':>9}{'err sci':>9}{'err rk4':>9}  {'scipy method rtol':<18}{'RK4 steps':>10}"
            f"{'derive':>8}{'lower':>8}")
    units = (f"{'':<{w}}{'':>6}{'/call':>9}{'ns/call':>9}{'ns/eval':>10}{'ns/call':>10}{'':>11}{'':>11}"
             f"{'rel':>9}{'rel':>9}{'rel':>9}  {'(Python)':<18}{'/horizon':>10}{'ms':>8}{'ms':>8}")
    lines = [head, units, "-" * len(head)]
    last = None
    for r in result.rows:
        if r.system != last and last is not None:
            lines.append("")
        last = r.system
        sc, rk = r.scipy, r.rk4
        lines.append(
            f"{r.name:<{w}}{r.ops:>6}{fmt_count(r.instr_apo):>9}{_ns(r.ns_apo):>9}{_ns(r.ns_scipy):>10}{_ns(r.ns_rk4):>10}"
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
        f"to be inlined), per system its kernels and its RK4 steps interleaved. "
        + scheme_note(result.wall_s, result.calls).replace("per function", "per kernel")
        + f" Batches are whole blocks of {BLOCK} calls (the table is ordered so that every block covers the horizon "
        f"evenly); an RK4 step whose block takes over {SLOW_BATCH_S:g} s is timed alone, at least 2 rounds. The 2-DOF "
        "kernels take (t, t_f = 20), the CWH ones tau = t_f - t.",
        counter_note(result.counts).replace("instr:", "instr (apogen):"),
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
    one = sorted({(r.system, r.rk4.steps) for r in result.rows if r.calls_rk4 <= BLOCK})
    if one:
        notes.append("C-RK4 batches of a single block: " + "; ".join(f"{sy} ({st} steps)" for sy, st in one) + ".")
    notes.append(
        "derive: 2-DOF, each kernel's assembly (series_kernel) inside "
        f"two_dof_kernels(Config().series, {DERIVE_TOL:g}, ...), whose total with the series terms of every method and "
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


def to_json(result: Result) -> dict:
    return {
        "suite": "lq",
        "settings": {"wall_s_per_kernel": result.wall_s, "max_calls": result.calls, "table": TABLE, "block": BLOCK,
                     "instruction_counter": result.counts.counter or None, "instruction_note": result.counts.note},
        "rows": [{"kernel": r.name, "system": r.system, "ops": r.ops, "instructions": r.instr_apo,
                  "ns_apogen": r.ns_apo, "median_ns_apogen": r.median_apo, "batch_calls": r.calls_apo,
                  "rounds": r.rounds, "ns_scipy": r.ns_scipy, "scipy": r.scipy.label, "scipy_matched": r.scipy_matched,
                  "ns_rk4": r.ns_rk4, "rk4_steps": r.rk4.steps, "rk4_matched": r.rk4_matched, "err_apogen": r.err_apo,
                  "err_scipy": r.scipy.err, "err_rk4": r.rk4.err, "target": r.target} for r in result.rows],
        "skipped": [{"kernel": n, "why": w} for n, w in result.skipped],
        "seconds": result.seconds,
    }


def main(args) -> int:
    from apogen.harness.bench.kernels import bench_options, write_json

    only = getattr(args, "only", None)
    only = [s.strip() for s in only.split(",") if s.strip()] if only else None
    try:
        result = run(only=only, gen_dir=getattr(args, "gen", None), **bench_options(args))
    except BenchError as exc:
        print(f"apogen bench: {exc}", file=sys.stderr)
        return 1
    print(format_table(result))
    if getattr(args, "json", None):
        write_json(args.json, to_json(result))
    return 0
