"""Validation sweep: every generated function against independent numerics over its envelope.

Errors are normwise relative, max|C - reference| / max|reference|, per output. Targets: 1e-10
for the double variant, 1e-5 for the float variant (whose inputs are rounded to float first and
whose reference is computed from the rounded inputs).
"""
from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from apogen.derive import envelope
from apogen.harness.check import reference as R
from apogen import default_generated
from apogen.harness.build.library import Library

TARGET = {"double": 1e-10, "float": 1e-5}
#: TPBVP cases are drawn where cond(Phi12) is at most this: the error of any method grows
#: with the conditioning, and near-singular horizons are tested separately (status codes).
MAX_COND = {"double": 1e4, "float": 30.0}
#: further SAA configurations (inertia, omega_t): Table B-2 and an asymmetric one
EXTRA_SAA = [
    (((300.0, 0.0, 0.0), (0.0, 100.0, 0.0), (0.0, 0.0, 200.0)), (0.1, 0.1, 0.1)),
    (((120.0, -8.0, 5.0), (-8.0, 90.0, 3.0), (5.0, 3.0, 60.0)), (-0.05, 0.12, 0.2)),
]


#: the independent computation each kind of row compares with
REFERENCE = {
    "stm": "an independent STM: scipy expm of the model matrix, or DOP853 integration of the STM "
           "equations (CWH |n t| <= 50, the elliptic model)",
    "tpbvp": "shooting: the boundary-value problem solved with the independent STM",
    "vprofile": "(6-1) evaluated with the independent STM",
    "quadrature": "quadrature of the series' recurrence on a fine grid",
    "lti": "DOP853 integration of the backward Riccati equation, and expm of the Hamiltonian",
    "numpy": "the NumPy truth model of the guidance law (apogen.harness.check.guidance_ref)",
}


@dataclass
class Row:
    function: str
    precision: str
    config: str
    cases: int
    max_error: float
    target: float
    #: what the row compares with
    reference: str = ""
    #: rows that cover several functions: function (without the prefix) -> its largest error
    functions: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return bool(self.max_error <= self.target)

    @property
    def per_function(self) -> dict:
        return self.functions or {self.function: self.max_error}


def _kind(name: str) -> str:
    for kind in ("stm", "vprofile"):
        if name.endswith(kind):
            return REFERENCE[kind]
    return REFERENCE["tpbvp"]


def _round(x, precision):
    a = np.asarray(x, dtype=np.float32 if precision == "float" else np.float64)
    return a.astype(np.float64)


def _saa_params(lib: Library):
    gp = next(f for f in lib.manifest["functions"] if f["name"] == "apo_saa_stm")["generation_parameters"]
    return np.array(gp["inertia"], float), np.array(gp["omega_t"], float)


def _cond12(phi):
    return np.linalg.cond(phi[:3, 3:])


class Sweep:
    """Draws cases for one library and compares every function with its reference."""

    def __init__(self, lib: Library, rng: np.random.Generator, cases: int):
        self.lib, self.rng, self.cases = lib, rng, cases
        self.p = lib.precision
        self.errors: dict[str, list[float]] = {}

    def record(self, name, got, ref):
        self.errors.setdefault(name, []).append(R.rel_err(got, ref))

    def r(self, *x):
        return _round(x if len(x) > 1 else x[0], self.p)

    # -- the envelope ---------------------------------------------------------------------
    def env(self, fn: str) -> dict:
        return self.lib.functions[fn].entry["envelope"]["inputs"]

    def pick(self, i: int, lo: float, hi: float, log: bool = False) -> float:
        """Case i: an end of [lo, hi] every fifth case (lo, then hi), else a random interior point."""
        if i % 10 == 0:
            return float(lo)
        if i % 10 == 5:
            return float(hi)
        u = self.rng.uniform(np.log10(lo), np.log10(hi)) if log else self.rng.uniform(lo, hi)
        return float(10 ** u if log else u)

    def state(self, i: int, fn: str, names: tuple[str, ...], typical: tuple[float, ...]):
        """State vectors of typical size; every seventh case at the envelope's bound (the maps are
        linear: the relative error does not depend on the scale, which only must not overflow)."""
        env = self.env(fn)
        out = []
        for name, size in zip(names, typical):
            b = env[name][1] if i % 7 == 3 else size
            out.append(self.r(self.rng.uniform(-b, b, 3)))
        return out

    # -- case generators --------------------------------------------------------------------
    def cwh(self):
        """n over its whole range (log-uniform) with its ends; |n t| up to the envelope's 1e4 rad
        (edges included); transfers up to n T = 6 pi, horizons down to the shortest (1 ms)."""
        rng, lib = self.rng, self.lib
        nlo, nhi = self.env("cwh_stm")["n"]
        for i in range(self.cases):
            n = float(self.r(self.pick(i, nlo, nhi, log=True)))
            span = 1e4 if i % 4 == 1 else 2 * np.pi  # the condition's edge, or about one orbit
            t = float(self.r(rng.choice([-1.0, 1.0]) * (span * (1 - 1e-6) if i % 8 == 1 else rng.uniform(0, span)) / n))
            st, phi = lib.cwh_stm(n, t)
            assert st == 0, (n, t)
            self.record("cwh_stm", phi, R.cwh_stm(n, t, "expm" if abs(n * t) > 50 else "integrate"))
        done = i = 0
        Tlo = self.env("cwh_tpbvp")["T"][0]
        amin, amax = envelope.CWH_TRANSFER_ANGLE_MIN[self.p], envelope.CWH_TRANSFER_ANGLE
        while done < self.cases:
            i += 1
            n = float(self.r(self.pick(i, nlo, nhi, log=True)))
            T = float(self.r(max(Tlo, amin / n) * (1 + 1e-6) if i % 9 == 4 else (amax / n) * (1 - 1e-6) if i % 9 == 7
                             else rng.uniform(0.05, amax) / n))
            ref_phi = R.cwh_stm(n, T, "expm")
            if _cond12(ref_phi) > MAX_COND[self.p]:
                continue
            r0, v0, rf = self.state(i, "cwh_tpbvp", ("r0", "v0", "rf"), (1000.0, 1.0, 50.0))
            dvi, dvf = R.shoot(R.linear_propagator(R.cwh_matrix(n), T), r0, v0, rf)
            self._tpbvp("cwh", (n, T, r0, v0, rf), dvi, dvf)
            # (6-1) form with the reference STM at -T
            pm = R.cwh_stm(n, -T, "expm")
            qd = pm[3:, 3:] @ np.linalg.solve(pm[:3, 3:], r0) + np.linalg.solve(ref_phi[:3, 3:], rf)
            st, got = self.lib.cwh_vprofile(n, T, r0, rf)
            assert st == 0
            self.record("cwh_vprofile", got, qd)
            done += 1

    def ell(self):
        """Over the certified envelope of the manifest (0 <= e <= e_max), with its edges: e = 0,
        e = e_max, and anomalies at +-theta_max."""
        rng, lib = self.rng, self.lib
        env = lib.functions["ell_stm"].entry["generation_parameters"]["envelope"]
        e_max, th_max = env["e"][1], env["theta"][1]
        for i in range(self.cases):
            e = 0.0 if i % 10 == 0 else e_max if i % 10 == 5 else float(self.r(rng.uniform(0, e_max)))
            th0 = float(self.r(rng.uniform(-np.pi, np.pi)))
            if i % 10 == 3:  # an end of the anomaly range, spanning back into it
                th0 = float(self.r(rng.choice([-1.0, 1.0]) * th_max))
            th = float(self.r(np.clip(th0 + rng.uniform(-2 * np.pi, 2 * np.pi), -th_max, th_max)))
            st, phi = lib.ell_stm(e, th0, th)
            assert st == 0
            self.record("ell_stm", phi, R.ell_stm(e, th0, th))
        done = 0
        while done < self.cases:
            e = float(self.r(rng.uniform(0, e_max)))
            th0 = float(self.r(rng.uniform(-np.pi, np.pi)))
            thf = float(self.r(th0 + rng.uniform(0.2, 3.0)))
            if _cond12(R.ell_stm(e, th0, thf)) > MAX_COND[self.p]:
                continue
            r0, v0, rf = self.r(rng.uniform(-1000, 1000, 3)), self.r(rng.uniform(-500, 500, 3)), self.r(rng.uniform(-50, 50, 3))
            dvi, dvf = R.shoot(R.ell_propagator(e, th0, thf), r0, v0, rf)
            self._tpbvp("ell", (e, th0, thf, r0, v0, rf), dvi, dvf)
            st, got = lib.ell_vprofile(e, th0, thf, r0, rf)
            assert st == 0
            self.record("ell_vprofile", got, v0 + dvi)
            done += 1

    def saa(self, tag=""):
        """Spans over the whole envelope |t| <= t_max (growth e^20 of the fastest mode) with its
        ends; horizons from the shortest to t_max."""
        rng, lib = self.rng, self.lib
        J, wt = _saa_params(lib)
        A, B, u = R.saa_matrices(J, wt)
        tlo, thi = self.env("saa_stm")["t"]
        for i in range(self.cases):
            t = float(self.r(self.pick(i, tlo, thi)))
            st, phi = lib.saa_stm(t)
            assert st == 0
            self.record("saa_stm" + tag, phi, R.saa_stm(J, wt, t, "expm"))
        done = i = 0
        Tlo, Thi = self.env("saa_tpbvp")["T"]
        while done < self.cases:
            i += 1
            T = float(self.r(self.pick(i, Tlo, Thi) if i % 3 else min(rng.uniform(1, 40), Thi)))
            ref_phi = R.saa_stm(J, wt, T, "expm")
            if _cond12(ref_phi) > MAX_COND[self.p]:
                continue
            a0, w0, af = self.state(i, "saa_tpbvp", ("alpha0", "rate0", "alphaf"), (0.3, 0.05, 0.05))
            dvi, dvf = R.shoot(R.linear_propagator(A, T, B @ u), a0, w0, af)
            self._tpbvp("saa", (T, a0, w0, af), dvi, dvf, tag)
            pm = R.saa_stm(J, wt, -T, "expm")
            qt = R.linear_propagator(A, T, B @ u)(np.zeros(6))[:3]
            qd = pm[3:, 3:] @ np.linalg.solve(pm[:3, 3:], a0) + np.linalg.solve(ref_phi[:3, 3:], af - qt)
            st, got = lib.saa_vprofile(T, a0, af)
            assert st == 0
            self.record("saa_vprofile" + tag, got, qd)
            done += 1

    def _tpbvp(self, fam, args, dvi, dvf, tag=""):
        st, gi, gf = getattr(self.lib, f"{fam}_tpbvp")(*args)
        assert st == 0, (fam, st, args)
        self.record(f"{fam}_tpbvp" + tag, np.concatenate([gi, gf]), np.concatenate([dvi, dvf]))
        st, cost = getattr(self.lib, f"{fam}_twoburn_cost")(*args)
        assert st == 0
        self.record(f"{fam}_twoburn_cost" + tag, cost, [np.abs(dvi).sum() + np.abs(dvf).sum()])


def _generate(tmp: Path, precision: str, saa=None, only=None, progress=None) -> Path:
    import apogen
    from apogen.config import Config, SaaConfig

    cfg = Config(precision=precision) if saa is None else Config(precision=precision, saa=SaaConfig(*saa))
    out = tmp / f"gen-{precision}-{abs(hash((saa, tuple(only or ())))) % 10**8}"
    apogen.generate(cfg, out, only, progress=progress)
    return out


def tree_precision(gen_dir: Path) -> str:
    import json

    return json.loads((Path(gen_dir) / "manifest.json").read_text(encoding="utf-8"))["precision"]


def _steps(precision: str, label: str) -> list[str]:
    """The steps of one library's validation, in order."""
    if label != "default":
        return ["the generation", "building the C", "saa"]
    steps = ["the generation", "building the C", "cwh", "ell", "saa", "the singular horizons"]
    return steps + (["the LQ kernels", "the guidance steps"] if precision == "double" else [])


def run(precisions=("double", "float"), cases: int = 60, seed: int = 2011, gen_dir: Path | None = None,
        extra_saa: bool = True, progress=None) -> list[Row]:
    """The rows of every library: per precision the ``gen_dir`` tree if it is of that precision
    (else the default generation in double, a generation in a temporary folder in float), then
    the SAA model generated for each of ``EXTRA_SAA`` (``extra_saa``). ``progress``
    (apogen.progress.Progress): one task, a step per generation, build and sweep."""
    from apogen.progress import Progress

    progress = progress or Progress(quiet=True)
    libs = [(p, label, saa) for p in precisions
            for label, saa in [("default", None)] + ([(f"saa-{i + 1}", x) for i, x in enumerate(EXTRA_SAA)]
                                                     if extra_saa else [])]
    rows: list[Row] = []
    with tempfile.TemporaryDirectory(prefix="apogen-validate-") as td, \
            progress.task("validating", total=sum(len(_steps(p, label)) for p, label, _ in libs)) as task:
        tmp = Path(td)

        def step(what, fn, *args):
            task.running(f"{precision} {label}: {what}")
            out = fn(*args)
            task.advance(f"{precision} {label}: {what}")
            return out

        for precision, label, saa in libs:
            if saa is not None:
                base = step("the generation", _generate, tmp, precision, saa, ["saa"], progress)
            elif gen_dir is not None and tree_precision(gen_dir) == precision:
                base = step("the generation", Path, gen_dir)
            elif precision == "double":
                base = step("the generation", lambda: default_generated(progress=progress))
            else:
                base = step("the generation", _generate, tmp, precision, None, None, progress)
            lib = step("building the C", Library, base)
            sw = Sweep(lib, np.random.default_rng(seed), cases)
            for fam in (("cwh", "ell", "saa") if label == "default" else ("saa",)):
                step(fam, getattr(sw, fam))
            for name, errs in sw.errors.items():
                rows.append(Row(name, precision, label, len(errs), max(errs), TARGET[precision], _kind(name)))
            if label == "default":
                from apogen.harness.check import singular

                # a generator of its own: the probe's draws do not depend on the sweep's
                rows.extend(step("the singular horizons", singular.rows, lib, np.random.default_rng(seed), cases))
                if precision == "double":
                    rows.extend(step("the LQ kernels", lq_rows, lib))
                    rows.extend(step("the guidance steps", guidance_rows, lib, seed))
    return rows


def guidance_rows(lib: Library, seed: int, cases: int = 40) -> list[Row]:
    """APF/AAPF steps (double) and their firing-margin variants (when the tree has them) against
    the NumPy truth model, per step (target 1e-12; 1e-9 for the estimates of steps that reach the
    projection box). A variant's init is its law's, validated in that law's row."""
    from apogen.harness.check import guidance as G

    rows = []
    variants = [(m, v) for m, v in G.VARIANTS if f"{m}_{v}_step" in lib.functions]
    for model, method in G.LAWS + tuple(variants):
        r = G.compare(lib, model, method, np.random.default_rng(seed), cases=cases)
        bad = r["status_mismatch"] > 0
        ref = REFERENCE["numpy"]
        base = method.removesuffix("_margin")
        rows.append(Row(f"{model}_{method}_step", "double", "numpy", r["steps"],
                        np.inf if bad else max(r["outputs"], r["state"]), G.TARGET, ref))
        if base == "aapf" and r["on_box"]:
            rows.append(Row(f"{model}_{method}_step", "double", "numpy, box", r["on_box"], r["state_on_box"],
                            G.TARGET_ON_BOX, ref + ", steps whose estimates reach the projection box"))
        if base != method:
            continue
        rows.append(Row(f"{model}_{method}_init", "double", "numpy", r["inits"], np.inf if bad else r["init"],
                        G.TARGET, ref + ": the state it writes"))
        if method == "aapf":
            rows.append(Row(f"{model}_aapf_horizon", "double", "numpy", r["horizons"],
                            np.inf if bad else r["horizon"], G.TARGET, ref + ": the gains it writes"))
    return rows


def lq_rows(lib: Library) -> list[Row]:
    """LQ kernels (double): series against quadrature of their recurrence (target 1e-8), LTI
    gains against the backward DRE and expm of the Hamiltonian (target 1e-9)."""
    from apogen.config import Config
    from apogen.harness.check import lq_reference as LR

    rows = []
    grid = np.linspace(0.0, 20.0, 8001)
    quad = REFERENCE["quadrature"]
    for method in ("pi", "hc1", "hc2", "hc3"):
        errs = LR.two_dof_errors(lib, method, grid)  # per order, over every 80th grid point
        rows.append(Row(f"lq_two_dof_{method}_k0..{len(errs) - 1}", "double", "quadrature", len(grid[::80]),
                        max(errs), 1e-8, quad, {f"lq_two_dof_{method}_k{k}": e for k, e in enumerate(errs)}))
    errs = LR.elliptic_errors(lib, Config().lq_elliptic)  # per order, over 11 of 4001 points
    rows.append(Row(f"lq_ell_final_hc2_k0..{len(errs) - 1}", "double", "quadrature", 11, max(errs), 1e-8,
                    quad, {f"lq_ell_final_hc2_k{k}": e for k, e in enumerate(errs)}))
    for inst in Config().lq:
        e_dre, e_expm = LR.lti_errors(lib, inst)
        rows.append(Row(f"lq_{inst.name}_gain", "double", "DRE", 6, e_dre, 1e-9, REFERENCE["lti"]))
        rows.append(Row(f"lq_{inst.name}_gain", "double", "expm", 3, e_expm, 1e-9, REFERENCE["lti"]))
    return rows


def measurements(rows: list[Row], manifest: dict, command: str) -> dict[str, dict]:
    """The accuracy part of the measurement record (apogen.measured) of the tree of ``manifest``:
    per function, the rows made on that tree (its precision and configuration: not the further
    SAA configurations, which are other generations) with their references, cases, errors and
    targets; the largest error of the rows held to the function's own target; whether every row
    met its target; and the function's code digest."""
    from apogen import measured

    digests = measured.digests(manifest)
    prec = manifest["precision"]
    targets = {f["name"]: f["accuracy"]["target"] for f in manifest["functions"]}
    out: dict[str, dict] = {}
    for r in rows:
        if r.precision != prec or r.config.startswith("saa-"):
            continue
        for fn, err in r.per_function.items():
            name = "apo_" + fn
            if name in digests:
                err = float(f"{err:.3g}") if np.isfinite(err) else None
                out.setdefault(name, []).append({"against": r.config, "reference": r.reference, "cases": r.cases,
                                                 "max_error": err, "target": r.target})
    record = {}
    for name, rs in out.items():
        own = [x["max_error"] for x in rs if x["target"] == targets[name]]
        ok = all(x["max_error"] is not None and x["max_error"] <= x["target"] for x in rs)
        record[name] = {"code_sha256": digests[name], "command": command, "target": targets[name],
                        "max_error": (max(own) if own and None not in own else None), "within_target": ok,
                        "comparisons": sum(x["cases"] for x in rs), "rows": rs}
    return record


def table(rows: list[Row]) -> str:
    w = max(24, max(len(r.function) for r in rows) + 2)
    out = [f"{'function':<{w}}{'precision':<10}{'against':<11}{'cases':>6}{'max rel err':>14}{'target':>10}  ok"]
    for r in rows:
        out.append(f"{r.function:<{w}}{r.precision:<10}{r.config:<11}{r.cases:>6}{r.max_error:>14.2e}{r.target:>10.0e}  "
                   f"{'yes' if r.ok else 'NO'}")
    return "\n".join(out)


#: cases per kernel of the everyday check, and of ``--full``
CASES, FULL_CASES = 30, 60


def main(args) -> int:
    """``apogen validate``: args.gen (the tree to validate; None: the default generation),
    args.precision (double, float, both; None: the tree's own, both with args.full), args.cases
    (None: CASES, FULL_CASES with args.full), args.seed, args.json (a file), args.record."""
    import json

    from apogen.output import write_file
    from apogen.progress import Progress

    full = getattr(args, "full", False)
    progress = Progress(quiet=getattr(args, "quiet", False))
    gen = Path(args.gen) if args.gen else default_generated(progress=progress)
    precision = args.precision or ("both" if full else tree_precision(gen))
    precisions = ("double", "float") if precision == "both" else (precision,)
    cases = args.cases or (FULL_CASES if full else CASES)
    progress.log(f"validating {gen}: {' and '.join(precisions)}, {cases} cases per kernel")
    rows = run(precisions, cases, args.seed, gen, progress=progress)
    print(table(rows))
    bad = [r for r in rows if not r.ok]
    print(f"{len(rows) - len(bad)} of {len(rows)} within target")
    if getattr(args, "record", False):
        from apogen import measured

        manifest = json.loads((gen / "manifest.json").read_text(encoding="utf-8"))
        if manifest["precision"] not in precisions:
            progress.log(f"--record: {gen} is a {manifest['precision']} tree, not validated here; nothing recorded")
        else:
            m = measurements(rows, manifest, f"apogen validate --cases {cases} --seed {args.seed}")
            missing = sorted(set(measured.digests(manifest)) - set(m))
            path = measured.update(gen, "accuracy", m)
            print(f"recorded the accuracy of {len(m)} functions in {path}"
                  + (f"; not measured: {', '.join(missing)}" if missing else "")
                  + "; run `apogen generate` to carry it into the manifest")
    if getattr(args, "json", None):
        write_file(args.json, json.dumps(
            {"rows": [{"function": r.function, "precision": r.precision, "against": r.config, "cases": r.cases,
                       "max_error": r.max_error if np.isfinite(r.max_error) else None, "target": r.target,
                       "ok": r.ok} for r in rows],
             "within_target": len(rows) - len(bad), "total": len(rows)}, indent=1) + "\n")
    return 1 if bad else 0
