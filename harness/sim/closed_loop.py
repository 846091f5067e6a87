"""Closed-loop runs of the APF / AAPF guidance laws on the linear models (CWH, SAA).

The plant is the coasting linear model itself (docs/derivations.md): between control instants the
state is propagated with the exact state transition matrix over one control period, so the only
error of a run is the law's. At every control instant ``t_k = k dt`` the runner

1. records the (pre-impulse) state, the law's parameters and its accumulated effort;
2. checks settling: the first ``t_k`` with ``||x - xf||_2 <= settle_radius`` is the settling time,
   and the cost at settling is the effort accumulated *before* that instant (the command issued
   at the settling instant is not counted);
3. calls ``law.step``; on ``HANDOVER`` (AAPF only) it switches for the rest of the run to the APF
   law of the same model with ``P = R'R / k`` (R from the AAPF theta at hand-over, k the
   configured gain), which is exactly the AAPF control law (6-5) with frozen estimates because
   the APF commands ``-k (P eps + grad_r)`` and fires on ``d/dt (1/2 eps'P eps + phi_r)``; the
   fallback law is stepped at the same instant, so no control instant is lost;
4. applies ``xd += dv`` and propagates ``[x; xd] = phi @ [x; xd]``.

Any status other than OK / HANDOVER raises ``RuntimeError`` naming the status and the time.

The law object is duck-typed (the generated C through ``apogen.harness.build.laws`` or the NumPy
reference ``apogen.harness.check.guidance_ref.NumpyLaw``)::

    law.model, law.method                       # "cwh" / "saa", "apf" / "aapf"
    law.init(*, n=None, omega_t=None, T=None, theta0=None) -> int
    law.step(dt, x, xd, xf, xfd, obs=None, obs_v=None, P=None) -> (int, dv[3], tau[3] or None)
    law.state                                   # dict: "effort", and "theta" (6,) for AAPF

Recorded histories (``Result``): index k is the control instant ``t_k``; ``x[k], xd[k]`` the state
before the impulse, ``dv[k]`` / ``tau[k]`` the command issued at ``t_k`` (zero at the last instant,
where no command is issued), ``theta[k]`` the AAPF parameters before the step (frozen after the
hand-over), ``effort[k]`` the effort accumulated before ``t_k`` (so ``effort[k_settle]`` is the
cost at settling). CWH effort is ``sum ||dv||_1`` (m/s); SAA effort is ``sum ||tau||_1 dt``
(N m s, the torque *including* the compensation ``omega_t x J omega_t``, docs/departures.md B6).

Obstacle hits: the dissertation gives no collision radius; ``hit_radius`` defaults to 10 m and
the distance is evaluated at the control instants only (between instants the coasting arc may
come closer; with dt = 1 s and speeds of order 1 m/s the difference is about a metre).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

OK, ERR_NONFINITE, ERR_DOMAIN, ERR_SINGULAR, ERR_RESULT, ERR_PERIOD, HANDOVER = range(7)
STATUS_NAMES = {0: "OK", 1: "ERR_NONFINITE", 2: "ERR_DOMAIN", 3: "ERR_SINGULAR", 4: "ERR_RESULT",
                5: "ERR_PERIOD", 6: "HANDOVER"}

#: settling radii of section 8.1: 10 m (CWH), 0.01 rad (SAA)
SETTLE_RADIUS = {"cwh": 10.0, "saa": 0.01}


@dataclass
class Scenario:
    """One closed-loop run. ``x0, xd0, xf, xfd`` are 3-vectors (m, m/s for cwh; rad, rad/s for
    saa); ``dt`` the control period (s); ``t_max`` the end time (s, the run has
    ``floor(t_max/dt) + 1`` control instants). ``settle_radius`` None: 10 m (cwh) / 0.01 rad (saa).
    ``n`` (rad/s) is the CWH mean motion, ``omega_t`` (rad/s, (3,)) the SAA target rate; ``T``
    (s) and ``theta0`` (6,) initialise the AAPF; ``P`` (3x3, default identity) is the APF gain.
    ``obstacles`` (N, 3) static positions (their rates are passed as zeros) or None (passed to
    the law as None: a law generated with N > 0 obstacles needs N positions -- put unused ones
    far away).
    ``hit_radius``: a control instant closer than this to an obstacle is a hit (not in the
    dissertation; our choice, 10 m). ``stop_at_settle``: end the run at the settling instant."""

    model: str
    method: str
    x0: np.ndarray
    xd0: np.ndarray
    xf: np.ndarray = field(default_factory=lambda: np.zeros(3))
    xfd: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dt: float = 1.0
    t_max: float = 4000.0
    settle_radius: float | None = None
    n: float | None = None
    omega_t: np.ndarray | None = None
    T: float | None = None
    theta0: np.ndarray | None = None
    P: np.ndarray | None = None
    obstacles: np.ndarray | None = None
    hit_radius: float = 10.0
    stop_at_settle: bool = False
    #: AAPF velocity-profile horizon: "fixed" (T constant, as (6-3) assumes) or "time_to_go"
    #: (T - t, never below t_floor, set through the law's horizon() before every step)
    horizon: str = "fixed"
    t_floor: float = 0.0

    def __post_init__(self):
        if self.model not in ("cwh", "saa"):
            raise ValueError(f"model must be 'cwh' or 'saa', got {self.model!r}")
        if self.method not in ("apf", "aapf"):
            raise ValueError(f"method must be 'apf' or 'aapf', got {self.method!r}")
        for name in ("x0", "xd0", "xf", "xfd"):
            setattr(self, name, np.asarray(getattr(self, name), float).reshape(3))
        if self.settle_radius is None:
            self.settle_radius = SETTLE_RADIUS[self.model]
        if self.omega_t is not None:
            self.omega_t = np.asarray(self.omega_t, float).reshape(3)
        if self.theta0 is not None:
            self.theta0 = np.asarray(self.theta0, float).reshape(6)
        if self.P is not None:
            self.P = np.asarray(self.P, float).reshape(3, 3)
        if self.obstacles is not None:
            self.obstacles = np.asarray(self.obstacles, float).reshape(-1, 3)
        if self.horizon not in ("fixed", "time_to_go"):
            raise ValueError(f"horizon must be 'fixed' or 'time_to_go', got {self.horizon!r}")
        if self.horizon == "time_to_go" and not self.t_floor > 0:
            raise ValueError("a time-to-go horizon needs t_floor > 0 (Phi12(0) is singular)")
        if not (self.dt > 0 and self.t_max >= 0):
            raise ValueError("dt must be > 0 and t_max >= 0")


@dataclass
class Result:
    t: np.ndarray            # (K,) control instants, s
    x: np.ndarray            # (K, 3) state before the impulse
    xd: np.ndarray           # (K, 3)
    dv: np.ndarray           # (K, 3) velocity / rate change commanded at t_k
    tau: np.ndarray | None   # (K, 3) torque (saa)
    theta: np.ndarray | None  # (K, 6) AAPF parameters before the step at t_k
    effort: np.ndarray       # (K,) effort accumulated before t_k
    settle_time: float | None
    cost_at_settle: float | None
    final_range: float       # ||x - xf|| at the last recorded instant
    final_effort: float      # total effort of the run (including the last command)
    min_obstacle_distance: float | None  # at control instants; None without obstacles
    hit: bool
    handover_time: float | None
    n_impulses: int          # control instants with a nonzero command (cwh dv, saa dv)

    def summary(self) -> dict:
        """The scalar outcomes (what a campaign keeps of a run)."""
        return {"settle_time": self.settle_time, "cost_at_settle": self.cost_at_settle,
                "final_range": self.final_range, "final_effort": self.final_effort,
                "min_obstacle_distance": self.min_obstacle_distance, "hit": self.hit,
                "handover_time": self.handover_time, "n_impulses": self.n_impulses}


# -- coasting models -----------------------------------------------------------------------
def coast_matrix(model: str, *, n: float | None = None, omega_t=None, J=None) -> np.ndarray:
    """The 6x6 homogeneous coasting matrix A of the model (SAA: the compensation torque is
    applied all the time, so the coast is homogeneous). ``J`` default ``Config().saa.inertia``."""
    from apogen.harness.check.reference import cwh_matrix, saa_matrices

    if model == "cwh":
        return cwh_matrix(float(n))
    if model == "saa":
        if J is None:
            from apogen.config import Config

            J = Config().saa.inertia
        return saa_matrices(np.asarray(J, float), np.asarray(omega_t, float))[0]
    raise ValueError(f"unknown model {model!r}")


def coast_stm(A, dt: float) -> np.ndarray:
    """expm(A dt) (scipy)."""
    from scipy.linalg import expm

    return expm(np.asarray(A, float) * float(dt))


def generated_stm(model: str, dt: float, *, n=None, omega_t=None, J=None, lib=None) -> tuple[np.ndarray, str]:
    """The coasting STM over one period from the generated kernels: apo_cwh_stm(n, dt), or
    apo_saa_stm(dt) when omega_t and J are the ones it was generated for; otherwise (an SAA
    sample with its own omega_t) scipy expm of the same linear model. Returns (phi, source)."""
    from apogen.harness.build.laws import library

    lib = lib or library()
    if model == "cwh":
        st, phi = lib.functions["cwh_stm"](float(n), float(dt))
        if st == 0:
            return phi, "apo_cwh_stm"
    else:
        gp = lib.functions["saa_stm"].entry["generation_parameters"]
        Jg = np.array(gp["inertia"], float)
        Jc = Jg if J is None else np.asarray(J, float)
        if np.array_equal(np.asarray(omega_t, float), np.array(gp["omega_t"], float)) and np.array_equal(Jc, Jg):
            st, phi = lib.functions["saa_stm"](float(dt))
            if st == 0:
                return phi, "apo_saa_stm"
    return coast_stm(coast_matrix(model, n=n, omega_t=omega_t, J=J), dt), "scipy expm"


def scenario_stm(scenario: Scenario, J=None) -> np.ndarray:
    """The STM over one control period of the scenario's coasting model (scipy expm)."""
    A = coast_matrix(scenario.model, n=scenario.n, omega_t=scenario.omega_t, J=J)
    return coast_stm(A, scenario.dt)


# -- the loop ------------------------------------------------------------------------------
def _init(law, scenario: Scenario, method: str, t: float):
    # exactly the arguments each law takes: cwh apf none, saa apf omega_t, aapf also (n,) T, theta0
    kw = {} if scenario.model == "cwh" else {"omega_t": scenario.omega_t}
    if method == "aapf":
        if scenario.model == "cwh":
            kw["n"] = scenario.n
        kw.update(T=scenario.T, theta0=scenario.theta0)
    st = law.init(**kw)
    if st != OK:
        raise RuntimeError(f"{scenario.model} {method} init returned {STATUS_NAMES.get(st, st)} at t = {t:g} s")


def _guidance_gain(model: str) -> float:
    from apogen.config import Config

    return float(Config().guidance[model].k)


def theta_to_R(theta) -> np.ndarray:
    r11, r12, r13, r22, r23, r33 = np.asarray(theta, float)
    return np.array([[r11, r12, r13], [0.0, r22, r23], [0.0, 0.0, r33]])


def simulate(law_factory, scenario: Scenario, phi, *, k_gain: float | None = None) -> Result:
    """Run ``scenario`` in closed loop. ``law_factory(model, method)`` returns a fresh law;
    ``phi`` is the 6x6 coasting STM over one control period ``scenario.dt``. ``k_gain`` (the
    gain used for the hand-over P = R'R / k) defaults to ``Config().guidance[model].k``."""
    sc = scenario
    model, method = sc.model, sc.method
    phi = np.ascontiguousarray(phi, dtype=float)
    if phi.shape != (6, 6):
        raise ValueError("phi must be 6x6")
    dt = float(sc.dt)
    K = int(math.floor(sc.t_max / dt + 1e-9)) + 1
    saa = model == "saa"
    aapf = method == "aapf"

    law = law_factory(model, method)
    _init(law, sc, method, 0.0)
    P = np.eye(3) if sc.P is None else sc.P
    obs = sc.obstacles
    obs_v = None if obs is None else np.zeros_like(obs)
    xf, xfd = sc.xf, sc.xfd
    r2 = float(sc.settle_radius) ** 2

    T = np.arange(K) * dt
    S = np.empty((K, 6))                     # [x, xd] before the impulse
    DV = np.zeros((K, 3))
    TAU = np.zeros((K, 3)) if saa else None
    TH = np.zeros((K, 6)) if aapf else None
    EFF = np.zeros(K)

    s = np.concatenate([sc.x0, sc.xd0])
    xfd_prop = float(np.dot(xfd, xfd)) != 0.0   # a moving goal: xf(t) = xf + xfd t
    k_settle = None
    handover_k = None
    effort_done = 0.0                         # effort of laws already retired (the AAPF)
    current, cur_aapf, cur_P = law, aapf, (None if aapf else P)
    step = current.step
    ex = np.empty(3)
    ttg = aapf and sc.horizon == "time_to_go"
    last = K - 1
    k = 0
    for k in range(K):
        S[k] = s
        st_dict = current.state
        eff = effort_done + st_dict["effort"]
        EFF[k] = eff
        if cur_aapf:
            TH[k] = st_dict["theta"]
        elif aapf:
            TH[k] = TH[k - 1]
        goal = xf + xfd * T[k] if xfd_prop else xf
        if k_settle is None:
            np.subtract(s[:3], goal, out=ex)
            if ex.dot(ex) <= r2:
                k_settle = k
                if sc.stop_at_settle:
                    break
        if k == last:
            break
        if cur_aapf and ttg:
            hs = current.horizon(max(sc.T - T[k], sc.t_floor))
            if hs != OK:
                raise RuntimeError(f"{model} aapf horizon returned {STATUS_NAMES.get(hs, hs)} at t = {T[k]:g} s")
        status, dv, tau = step(dt, s[:3], s[3:], goal, xfd, obs, obs_v, cur_P)
        if status != OK:
            if status == HANDOVER and cur_aapf:
                handover_k = k
                theta = np.array(current.state["theta"], float)
                R = theta_to_R(theta)
                gain = _guidance_gain(model) if k_gain is None else float(k_gain)
                cur_P = R.T @ R / gain
                effort_done += current.state["effort"]
                current = law_factory(model, "apf")
                _init(current, sc, "apf", float(T[k]))
                cur_aapf = False
                step = current.step
                status, dv, tau = step(dt, s[:3], s[3:], goal, xfd, obs, obs_v, cur_P)
            if status != OK:
                raise RuntimeError(f"{model} {'aapf' if cur_aapf else 'apf'} step returned "
                                   f"{STATUS_NAMES.get(status, status)} ({status}) at t = {T[k]:g} s")
        DV[k] = dv
        if saa and tau is not None:
            TAU[k] = tau
        s[3:] += dv
        s = phi @ s
    kend = k + 1
    final_effort = effort_done + current.state["effort"]

    t_hist = T[:kend]
    X = S[:kend, :3]
    final_range = float(np.linalg.norm(X[-1] - (xf + xfd * t_hist[-1])))
    if obs is not None and len(obs):
        d = np.sqrt(((X[:, None, :] - obs[None, :, :]) ** 2).sum(axis=2))
        dmin = float(d.min())
        hit = bool(dmin < sc.hit_radius)
    else:
        dmin, hit = None, False
    dvk = DV[:kend]
    n_imp = int(np.count_nonzero(np.any(dvk != 0.0, axis=1)))
    return Result(
        t=t_hist, x=X.copy(), xd=S[:kend, 3:].copy(), dv=dvk, tau=None if TAU is None else TAU[:kend],
        theta=None if TH is None else TH[:kend], effort=EFF[:kend],
        settle_time=None if k_settle is None else float(T[k_settle]),
        cost_at_settle=None if k_settle is None else float(EFF[k_settle]),
        final_range=final_range, final_effort=float(final_effort), min_obstacle_distance=dmin, hit=hit,
        handover_time=None if handover_k is None else float(T[handover_k]), n_impulses=n_imp)
