"""The certified envelope: the range of every kernel input over which its accuracy is stated.

The generated C rejects an input outside its range (APO_ERR_DOMAIN; NaN and inf give
APO_ERR_NONFINITE), so that status 0 means "within the stated accuracy". The ranges are wide
where the mathematics is scale-free (a linear map's relative error does not depend on the size
of the state: there they only keep every intermediate far from overflow, also in float) and
tight where accuracy depends on the value (anomalies, eccentricity, horizons near singular
sets). `apogen validate` draws cases over these ranges and at their edges.
"""
from __future__ import annotations

import math

#: relative positions [m] and rates [m/s]: far beyond proximity operations, far below overflow
POSITION_M = 1.0e7
RATE_M_S = 1.0e4
#: the elliptic model's rates are d/dtheta [m/rad]: a rate of RATE_M_S at the smallest mean motion
RATE_M_RAD = 1.0e10
#: relative attitude [rad] (the small-angle model) and its rate [rad/s]
ANGLE_RAD = math.pi
ANGULAR_RATE = 10.0
#: mean motion [rad/s]: from beyond lunar distance (2.7e-6) to a low orbit about a small body
MEAN_MOTION = (1.0e-6, 1.0e-2)
#: |n t| of an STM [rad] (about 1600 orbits; the secular terms keep the normwise error small)
CWH_STM_ANGLE = 1.0e4
#: transfer angle n T of a boundary value problem [rad]: three orbits (the singular horizons
#: n T = 2 pi k and the in-plane roots inside it are guarded by the conditioning of Phi12)
CWH_TRANSFER_ANGLE = 6.0 * math.pi
#: the shortest transfer angle n T [rad], per precision: below it the closed form's cancellation
#: (1 - cos nT, sin nT - nT) costs about eps / (nT)^0.7 (double: 8e-13 at 1e-5, 5e-10 at 1e-9)
CWH_TRANSFER_ANGLE_MIN = {"double": 1.0e-5, "float": 1.0e-2}
#: the span theta_f - theta0 of an elliptic transfer [rad]: one revolution. Past it the in-plane
#: singular span moves beyond 2 pi (2.08 pi at e = 0.8, theta0 near 3 rad), where the error near
#: it is kappa_F times a larger STM error (7.7e-10 at kappa_F = 3.4e5, against 4.2e-11 at
#: kappa_F = 8.6e5 for spans up to 2 pi: e in {0.5, 0.7, 0.8}, 25 theta0, the 50-digit reference)
ELL_TRANSFER_SPAN = 2.0 * math.pi
#: the shortest horizon [s]: dv ~ |r| / T stays far from overflow (also the shortest LQ horizon tf)
HORIZON_MIN_S = 1.0e-3
#: the longest LQ horizon tf [s], the upper end of the time to go of the CWH gains: every
#: exponential of their modal form decays with tau, so S(tau) is bounded and converged long before
LQ_TAU_MAX_S = 1.0e30
#: the shortest SAA transfer [s], per precision (the error grows as about 2.4e-15 s / T in double)
SAA_HORIZON_MIN_S = {"double": 1.0e-3, "float": 0.5}
#: SAA horizons: |t| <= SAA_GROWTH / (largest |Re lambda| of A), so that no mode grows by more
#: than e^SAA_GROWTH over the span (capped at SAA_SPAN_MAX_S). A transfer's error grows as
#: eps e^(2 sigma T) (the growing and decaying modes meet in Phi12^-1): its horizon is held to
#: sigma T <= SAA_TRANSFER_GROWTH (double 5, float 2: apogen validate over the envelope)
SAA_GROWTH = 20.0
SAA_TRANSFER_GROWTH = {"double": 5.0, "float": 2.0}
SAA_SPAN_MAX_S = 1.0e4


def symmetric(m: float) -> tuple[float, float]:
    return (-float(m), float(m))

#: the AAPF velocity profile's transfer time [s] (its ||A T||_1 guard is the tighter bound)
AAPF_HORIZON_MAX_S = 1.0e7
#: |t| and |t_f| of the two-DOF series kernels [s]: their partial sums are polynomials of
#: degree up to 7 in t - t_f, far from overflow here (float: (2e4)^7 ~ 1e30)
SERIES_TIME_S = {"double": 1.0e6, "float": 1.0e4}
#: the span t_f - t of the two-DOF series [s]: the horizon of the Table 7-1 example
SERIES_SPAN_S = 20.0
