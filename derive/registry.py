"""The kernel registry: every generated function is one entry here.

An entry is a builder ``config -> list[Kernel]``; adding a kernel means adding a derivation
and a line below, not a new pipeline.
"""
from __future__ import annotations

from typing import Callable

from apogen.derive import envelope, guidance, kernels, lq_kernels, models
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

REGISTRY: dict[str, Callable] = {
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
}


def build_all(cfg) -> list[Kernel]:
    out: list[Kernel] = []
    for name in REGISTRY:
        out.extend(REGISTRY[name](cfg))
    return out
