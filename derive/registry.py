"""The kernel registry: every generated function is one entry here.

An entry is a builder ``config -> list[Kernel]``; adding a kernel means adding a derivation
and a line below, not a new pipeline.
"""
from __future__ import annotations

import dataclasses
import functools
from typing import Callable

from apogen.derive import envelope, guidance, kernels, lq_kernels, models, planner
from apogen.derive.ir import Kernel


def _linear(model_fn: Callable, cfg) -> list[Kernel]:
    m = model_fn(cfg)
    tol = cfg.singular_tol
    return [kernels.stm_kernel(m), *kernels.tpbvp_kernels(m, tol), kernels.vprofile_kernel(m, tol)]


#: smallest pivot (or conditioning) accepted in the LQ solves, per precision
LQ_TOL = {"double": 1e-13, "float": 1e-6}

#: the elliptic kernels' certified envelope (e_max, |theta| max in rad), per precision. The STM
#: alone holds its target further out (tests/test_envelope.py: e 0.99 and 1e4 rad in double);
#: the TPBVP's arrival burn, a difference of Phi21 r0 and Phi22 v, loses digits as e grows and
#: sets these (tests/test_tpbvp_guard.py, apogen validate; docs/derivations.md 2.6)
ELL_ENVELOPE = {"double": (0.8, 1e3), "float": (0.5, 100.0)}

_BUILDERS: dict[str, Callable] = {
    "cwh": lambda cfg: _linear(lambda c: models.cwh_model(c.precision), cfg),
    "ell": lambda cfg: _linear(lambda c: models.ell_model(*ELL_ENVELOPE[c.precision]), cfg),
    "saa": lambda cfg: _linear(lambda c: models.saa_model(c.saa.inertia, c.saa.omega_t, c.precision), cfg),
    "lq_cwh": lambda cfg: [lq_kernels.lti_gain_kernel(inst, LQ_TOL[cfg.precision]) for inst in cfg.lq],
    "lq_two_dof": lambda cfg: lq_kernels.two_dof_kernels(cfg.series, LQ_TOL[cfg.precision],
                                                         envelope.SERIES_TIME_S[cfg.precision],
                                                         envelope.SERIES_SPAN_S),
    "lq_ell_final": lambda cfg: lq_kernels.elliptic_final_approach_kernels(cfg.lq_elliptic, LQ_TOL[cfg.precision]),
    "guid_cwh": lambda cfg: guidance.apf_kernels("cwh", cfg.guidance["cwh"])
    + guidance.aapf_kernels("cwh", cfg.guidance["cwh"], cfg.singular_tol),
    "guid_saa": lambda cfg: guidance.apf_kernels("saa", cfg.guidance["saa"], cfg.saa.inertia)
    + guidance.aapf_kernels("saa", cfg.guidance["saa"], cfg.singular_tol, cfg.saa.inertia),
    "plan_cwh": lambda cfg: ([planner.plan_kernel(cfg.planner, cfg.precision)]
                             + ([planner.plan_kernel(cfg.planner, cfg.precision, keepout=True)]
                                if cfg.planner.keepout_intervals else [])) if cfg.planner.enabled else [],
}

#: the configuration each entry's builder reads besides the precision (which every entry reads):
#: ``Config`` fields, or dotted paths into them (``guidance.cwh``, ``saa.inertia``). The
#: derivation cache keys an entry on these alone (apogen.pipeline.cache_key), so an edit of one
#: table derives only the entries that read it again; an entry missing here is keyed on the whole
#: configuration. ``tpbvp`` is the singular tolerance (``Config.singular_tol``).
#: tests/test_pipeline_cache.py changes every part an entry does not declare and checks its kernels.
READS: dict[str, tuple[str, ...]] = {
    "cwh": ("tpbvp",),
    "ell": ("tpbvp",),
    "saa": ("saa", "tpbvp"),
    "lq_cwh": ("lq",),
    "lq_two_dof": ("series",),
    "lq_ell_final": ("lq_elliptic",),
    "guid_cwh": ("guidance.cwh", "tpbvp"),
    "guid_saa": ("guidance.saa", "saa.inertia", "tpbvp"),
    "plan_cwh": ("planner",),
}


_METRIC = "normwise relative: max|x - x_ref| / max|x_ref| over each output"
_LINEAR_REF = ("scipy solve_ivp (DOP853) of the model's equations for the STM, shooting for the boundary value "
               "problems, scipy expm; near the singular horizons a 50-digit mpmath solution "
               "(tests/test_tpbvp_guard.py)")
#: the accuracy every entry's functions are certified to over their envelope, per precision,
#: and the independent computation `apogen validate` measures them against
ACCURACY = {
    "cwh": ({"double": 1e-10, "float": 1e-5}, _LINEAR_REF),
    "ell": ({"double": 1e-10, "float": 1e-5}, _LINEAR_REF.replace("model's equations", "time-domain (A-5) equations")),
    "saa": ({"double": 1e-10, "float": 1e-5}, _LINEAR_REF),
    "lq_cwh": ({"double": 1e-9, "float": 1e-5}, "backward integration of the differential Riccati equation "
               "(solve_ivp) and expm of the Hamiltonian"),
    # float: the partial sums are polynomials of degree up to 7 in t - t_f over spans of 20 s,
    # whose terms reach about 250 times |S|: the order-7 PI series is at 1.1e-5 of max|S|
    "lq_two_dof": ({"double": 1e-8, "float": 3e-5}, "quadrature of the series recurrence (solve_ivp)"),
    "lq_ell_final": ({"double": 1e-8, "float": 1e-5}, "quadrature of the series recurrence (solve_ivp)"),
    "guid_cwh": ({"double": 1e-12, "float": 1e-5}, "the NumPy truth model of the law (harness/check/guidance_ref.py); "
                 "1e-9 for estimates that reach the projection box"),
    "guid_saa": ({"double": 1e-12, "float": 1e-5}, "the NumPy truth model of the law (harness/check/guidance_ref.py); "
                 "1e-9 for estimates that reach the projection box"),
    # the plan's velocity change against the linear programme's optimum (the certified gap bounds it)
    "plan_cwh": ({"double": 1e-7, "float": 1e-2}, "scipy linprog (HiGHS) of the same zero-order-hold programme, "
                 "its matrices from scipy expm (harness/check/planner_ref.py)"),
}


def build(name: str, cfg) -> list[Kernel]:
    """The kernels of one registry entry, each with the accuracy it is certified to."""
    targets, ref = ACCURACY[name]
    acc = {"metric": _METRIC, "target": targets[cfg.precision], "reference": ref, "measured_by": "apogen validate"}
    return [dataclasses.replace(k, accuracy=acc) for k in _BUILDERS[name](cfg)]


#: entry name -> (config -> kernels)
REGISTRY: dict[str, Callable] = {name: functools.partial(build, name) for name in _BUILDERS}


def build_all(cfg) -> list[Kernel]:
    out: list[Kernel] = []
    for name in REGISTRY:
        out.extend(REGISTRY[name](cfg))
    return out
