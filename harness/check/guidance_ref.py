"""NumPy truth model of the APF / AAPF guidance steps (CWH and SAA), for validating the generated C.

Written straight from the step semantics in README.md (Guidance), docs/derivations.md (section 7) and docs/departures.md (B3 to
B10), and the dissertation's equations 5-3 and 6-1..6-5, and nothing else: no derivation
code is used. Double precision throughout; matrix inverses are ``np.linalg.solve``, the
pseudo-inverse of (6-3) a minimum-norm least-squares solve.

Choices where the contract leaves room (the reading closest to docs/departures.md):

* ``ERR_RESULT`` is applied to the APF steps as well (the contract states it only for the AAPF):
  any non-finite output or effort, e.g. from an overflowing ``k * grad``, returns ERR_RESULT
  (README: "the result overflowed for these arguments").
* cwh APF takes no control period; its ``dt`` argument is ignored entirely (not even checked for
  finiteness), because the C function has no such argument.
* ``init`` checks non-finite arguments first (ERR_NONFINITE), then the domain (n <= 0, T <= 0,
  theta0 outside the box: ERR_DOMAIN), then Phi12(T) (ERR_SINGULAR when its Frobenius
  condition number ``||Phi12||_F ||adj Phi12||_F / |det Phi12|`` is ``1/singular_tol`` or more,
  i.e. ``det^2 <= singular_tol^2 ||Phi12||_F^2 ||adj Phi12||_F^2``, the tpbvp criterion of
  docs/derivations.md section 4; ``singular_tol`` defaults to ``Config().singular_tol``, 1e-6),
  then a non-finite Kd or Kf
  (ERR_RESULT). A failed ``init`` leaves the previous state.
* Obstacles: arrays of shape (N, 3) when N = ``gcfg.n_obstacles`` > 0, ignored when N = 0 (the
  SAA steps of the contract have no obstacle arguments; with N > 0 configured they enter exactly
  as for CWH).
* The clipped impulse keeps the direction of D (``dv = D min(1, bound/||D||)``); only an
  unclipped impulse makes ``xd + dv - xfd`` equal to ``-k grad`` (section 6.2).
* A singular W W' inside the RK4 stages (the 2-3 hand-over check is only at the step's start)
  yields non-finite values and hence ERR_RESULT.
* The margin variants (methods ``apf_margin``, ``aapf_margin``; docs/departures.md B4a) fire when
  ``phidot >= fire_margin * min(phidot_cmd, 0)``, with ``phidot_cmd`` the same rate evaluated anew
  at the commanded velocity ``xd + D`` (for the AAPF theta_dot is solved again there); everything
  else is the method's law. Their init is the method's.
"""
from __future__ import annotations

import copy

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from apogen.harness.check.reference import saa_matrices

STATUS = {"OK": 0, "ERR_NONFINITE": 1, "ERR_DOMAIN": 2, "ERR_SINGULAR": 3, "ERR_RESULT": 4, "ERR_PERIOD": 5,
          "HANDOVER": 6}
OK, ERR_NONFINITE, ERR_DOMAIN, ERR_SINGULAR, ERR_RESULT, ERR_PERIOD, HANDOVER = range(7)


def _finite(*arrays) -> bool:
    return all(np.all(np.isfinite(np.asarray(a, float))) for a in arrays if a is not None)


def _vec(a, shape, name):
    a = np.array(a, dtype=float)
    if a.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")
    return a


def R_of(theta) -> np.ndarray:
    """R = [[rho11, rho12, rho13], [0, rho22, rho23], [0, 0, rho33]] from theta (6,)."""
    t = np.asarray(theta, float)
    return np.array([[t[0], t[1], t[2]], [0.0, t[3], t[4]], [0.0, 0.0, t[5]]])


def P_of(theta) -> np.ndarray:
    """Pa = R'R."""
    R = R_of(theta)
    return R.T @ R


def W_of(theta, eps) -> np.ndarray:
    """W = Y + Z (3x6) exactly as printed in the contract (docs/derivations.md section 7)."""
    r11, r12, r13, r22, r23, r33 = np.asarray(theta, float)
    e1, e2, e3 = np.asarray(eps, float)
    xi1, xi2, xi3 = R_of(theta) @ np.asarray(eps, float)
    Y = np.array([[xi1, 0, 0, 0, 0, 0],
                  [0, xi1, 0, xi2, 0, 0],
                  [0, 0, xi1, 0, xi2, xi3]], float)
    Z = np.array([[r11 * e1, r11 * e2, r11 * e3, 0, 0, 0],
                  [r12 * e1, r12 * e2, r12 * e3, r22 * e2, r22 * e3, 0],
                  [r13 * e1, r13 * e2, r13 * e3, r23 * e2, r23 * e3, r33 * e3]], float)
    return Y + Z


def cwh_blocks(n: float) -> tuple[np.ndarray, np.ndarray]:
    A21 = np.diag([3 * n * n, 0.0, -n * n])
    A22 = np.array([[0.0, 2 * n, 0.0], [-2 * n, 0.0, 0.0], [0.0, 0.0, 0.0]])
    return A21, A22


def saa_blocks(J, omega_t) -> tuple[np.ndarray, np.ndarray]:
    A = saa_matrices(J, omega_t)[0]
    return A[3:, :3].copy(), A[3:, 3:].copy()


def _leading_minors_positive(S) -> bool:
    return S[0, 0] > 0 and np.linalg.det(S[:2, :2]) > 0 and np.linalg.det(S) > 0


#: the laws' methods: the dissertation's and their firing-margin variants
METHODS = ("apf", "aapf", "apf_margin", "aapf_margin")


class NumpyLaw:
    """One guidance law: ``model`` in {"cwh", "saa"}, ``method`` in ``METHODS`` (a margin
    variant reads ``gcfg.fire_margin``).

    ``gcfg`` is an ``apogen.config.GuidanceConfig``; ``inertia`` the 3x3 J for saa (default
    ``Config().saa.inertia``); ``singular_tol`` the Phi12 criterion (default
    ``Config().singular_tol``). Call ``init`` before ``step``. ``state`` is a fresh dict after
    every successful ``init``/``step`` (arrays are copies; mutate at your own risk).
    """

    def __init__(self, model: str, method: str, gcfg, inertia=None, singular_tol: float | None = None):
        if model not in ("cwh", "saa") or method not in METHODS:
            raise ValueError(f"unknown law {model}/{method}")
        from apogen.config import Config

        base = method.removesuffix("_margin")
        if base != method and gcfg.fire_margin is None:
            raise ValueError(f"{model} has no firing margin (fire_margin is None)")
        self.model, self.method, self.base, self.g = model, method, base, gcfg
        #: the firing margin of a variant, None for the dissertation's law
        self.margin = None if base == method else float(gcfg.fire_margin)
        self.N = int(gcfg.n_obstacles)
        self.k, self.psi, self.sigma = float(gcfg.k), float(gcfg.psi), float(gcfg.sigma)
        self.Ns = np.array(gcfg.shape, float)
        self.bound = float(gcfg.bound)
        self.theta_min, self.theta_max = np.array(gcfg.theta_min, float), np.array(gcfg.theta_max, float)
        self.substeps = int(gcfg.substeps)
        self.handover_radius, self.rank_tol = float(gcfg.handover_radius), float(gcfg.rank_tol)
        self.J = np.array(Config().saa.inertia if inertia is None else inertia, float)
        self.singular_tol = Config().singular_tol if singular_tol is None else float(singular_tol)
        self.state: dict | None = None

    # -- pieces ---------------------------------------------------------------------------
    def coast_blocks(self, *, n=None, omega_t=None) -> tuple[np.ndarray, np.ndarray]:
        """(A21, A22) of xdd = A21 x + A22 xd; from the state when n / omega_t is not given."""
        if self.model == "cwh":
            return cwh_blocks(self.state["n"] if n is None else n)
        return saa_blocks(self.J, self.state["omega_t"] if omega_t is None else omega_t)

    def comp(self, omega_t=None) -> np.ndarray:
        """Compensation torque omega_t x (J omega_t) (saa)."""
        w = np.asarray(self.state["omega_t"] if omega_t is None else omega_t, float)
        return np.cross(w, self.J @ w)

    def repulsive(self, x, obs):
        """(phi_r, grad_r, g) with g[i] the gradient in x of obstacle term i."""
        g = np.zeros((self.N, 3))
        phi = 0.0
        for i in range(self.N):
            d = np.asarray(x, float) - obs[i]
            E = np.exp(-(d @ self.Ns @ d) / self.sigma)
            phi += self.psi * E
            g[i] = -(2 * self.psi / self.sigma) * E * (self.Ns @ d)
        return phi, g.sum(axis=0), g

    def gains(self, T: float, *, n=None, omega_t=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Kd, Kf, Phi12) for horizon T: Kf = Phi12^-1, Kd = -Phi12^-1 Phi11 (no singularity check)."""
        A21, A22 = self.coast_blocks(n=n, omega_t=omega_t)
        A = np.block([[np.zeros((3, 3)), np.eye(3)], [A21, A22]])
        Phi = expm(A * T)
        Phi11, Phi12 = Phi[:3, :3], Phi[:3, 3:]
        Kf = np.linalg.solve(Phi12, np.eye(3))
        Kd = -np.linalg.solve(Phi12, Phi11)
        return Kd, Kf, Phi12

    def error(self, theta, x, xf) -> np.ndarray:
        """e = Kd x + Kf xf + Pa eps (6-2)."""
        x, xf = np.asarray(x, float), np.asarray(xf, float)
        return self.state["Kd"] @ x + self.state["Kf"] @ xf + P_of(theta) @ (x - xf)

    def theta_dot(self, theta, x, xd, xf, xfd) -> np.ndarray:
        """The update law (6-3): -W' (W W')^-1 [Kd xd + Kf xfd + Pa (xd - xfd) + e], evaluated as the
        minimum-norm least-squares solution (SVD, numpy.linalg.lstsq): W' (W W')^-1 is the
        pseudo-inverse of the full-row-rank W, and not forming W W' keeps the rounding at cond(W)."""
        x, xd, xf, xfd = (np.asarray(a, float) for a in (x, xd, xf, xfd))
        eps = x - xf
        W = W_of(theta, eps)
        rhs = self.state["Kd"] @ xd + self.state["Kf"] @ xfd + P_of(theta) @ (xd - xfd) + self.error(theta, x, xf)
        return -np.linalg.lstsq(W, rhs, rcond=None)[0]

    def apf_phi_dot(self, x, xd, xf, xfd, obs, obs_v, P) -> float:
        """phidot of the APF (5-3) with Ps = (P + P')/2."""
        Ps = 0.5 * (np.asarray(P, float) + np.asarray(P, float).T)
        eps = x - xf
        _, grad_r, g = self.repulsive(x, obs)
        grad = Ps @ eps + grad_r
        return float(grad @ xd - (Ps @ eps) @ xfd - sum(g[i] @ obs_v[i] for i in range(self.N)))

    def aapf_phi_dot(self, theta, x, xd, xf, xfd, obs, obs_v) -> float:
        """phidot of phi = phi_a(theta) + k phi_r along (x, theta_dot(x, xd)), obstacles moving."""
        eps = x - xf
        Pa = P_of(theta)
        _, grad_r, g = self.repulsive(x, obs)
        td0 = self.theta_dot(theta, x, xd, xf, xfd)
        return float(0.5 * eps @ W_of(theta, eps) @ td0 + (Pa @ eps + self.k * grad_r) @ xd - (Pa @ eps) @ xfd
                     - self.k * sum(g[i] @ obs_v[i] for i in range(self.N)))

    def phi_dot(self, x, xd, xf, xfd, obs=None, obs_v=None, P=None) -> float:
        """phidot of the law's firing potential at the current state (what its test compares)."""
        x, xd, xf, xfd = (np.asarray(a, float) for a in (x, xd, xf, xfd))
        if self.N == 0:
            obs = obs_v = np.zeros((0, 3))
        if self.base == "apf":
            return self.apf_phi_dot(x, xd, xf, xfd, obs, obs_v, P)
        return self.aapf_phi_dot(self.state["theta"], x, xd, xf, xfd, obs, obs_v)

    def coast_theta_rhs(self, xf, xfd):
        """f(s, z) of z = (x, xd, theta): coasting dynamics plus (6-3) with the goal moving."""
        A21, A22 = self.coast_blocks()
        xf, xfd = np.asarray(xf, float), np.asarray(xfd, float)

        def f(s, z):
            x, xd, th = z[:3], z[3:6], z[6:]
            return np.concatenate([xd, A21 @ x + A22 @ xd, self.theta_dot(th, x, xd, xf + xfd * s, xfd)])

        return f

    def propagate_theta(self, dt, x, xd, xf, xfd, theta, project: bool = True) -> np.ndarray:
        """theta after dt: ``substeps`` classical RK4 steps on z, box projection after each."""
        f = self.coast_theta_rhs(xf, xfd)
        m = self.substeps
        h = dt / m
        z = np.concatenate([x, xd, theta]).astype(float)
        for j in range(m):
            s = j * h
            k1 = f(s, z)
            k2 = f(s + h / 2, z + h / 2 * k1)
            k3 = f(s + h / 2, z + h / 2 * k2)
            k4 = f(s + h, z + h * k3)
            z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            if project:
                z[6:] = np.clip(z[6:], self.theta_min, self.theta_max)
        return z[6:]

    # -- impulse (shared by APF and AAPF) ------------------------------------------------
    def _impulse(self, fired, D, dt):
        """(dv, tau, effort increment) for the model's actuator."""
        if self.model == "cwh":
            nD = np.linalg.norm(D)
            if not fired or nD == 0.0:
                return np.zeros(3), None, 0.0
            dv = D * min(1.0, self.bound / nD)
            return dv, None, float(np.abs(dv).sum())
        comp = self.comp()
        if fired:
            tau = np.clip(comp + self.J @ D / dt, -self.bound, self.bound)
            dw = np.linalg.solve(self.J, tau - comp) * dt
        else:
            tau, dw = comp.copy(), np.zeros(3)
        return dw, tau, float(np.abs(tau).sum() * dt)

    def _fires(self, phidot: float, phidot_cmd) -> bool:
        """The firing test: phidot >= 0, or with the margin phidot >= margin min(phidot_cmd(), 0)."""
        if self.margin is None:
            return phidot >= 0
        return phidot >= self.margin * min(phidot_cmd(), 0.0)

    def _fail(self, status):
        return status, np.zeros(3), (np.zeros(3) if self.model == "saa" else None)

    # -- API ------------------------------------------------------------------------------
    def init(self, *, n=None, omega_t=None, T=None, theta0=None) -> int:
        need = {("cwh", "apf"): set(), ("saa", "apf"): {"omega_t"}, ("cwh", "aapf"): {"n", "T", "theta0"},
                ("saa", "aapf"): {"omega_t", "T", "theta0"}}[(self.model, self.base)]
        given = {k for k, v in dict(n=n, omega_t=omega_t, T=T, theta0=theta0).items() if v is not None}
        if given != need:
            raise TypeError(f"{self.model} {self.method} init takes {sorted(need)}, got {sorted(given)}")
        if omega_t is not None:
            omega_t = _vec(omega_t, (3,), "omega_t")
        if theta0 is not None:
            theta0 = _vec(theta0, (6,), "theta0")
        if not _finite(n, omega_t, T, theta0):
            return ERR_NONFINITE
        if self.base == "apf":
            self.state = {"effort": 0.0} if self.model == "cwh" else {"omega_t": omega_t.copy(), "effort": 0.0}
            return OK
        if T <= 0 or (self.model == "cwh" and n <= 0):
            return ERR_DOMAIN
        if np.any(theta0 < self.theta_min) or np.any(theta0 > self.theta_max):
            return ERR_DOMAIN
        A21, A22 = cwh_blocks(n) if self.model == "cwh" else saa_blocks(self.J, omega_t)
        Phi = expm(np.block([[np.zeros((3, 3)), np.eye(3)], [A21, A22]]) * float(T))
        if not _finite(Phi):
            return ERR_RESULT
        Phi11, Phi12 = Phi[:3, :3], Phi[:3, 3:]
        c0, c1, c2 = Phi12.T  # the rows of adj(Phi12) are the cross products of its columns
        adj = np.array([np.cross(c1, c2), np.cross(c2, c0), np.cross(c0, c1)])
        det = float(c0 @ adj[0])
        if not det**2 > self.singular_tol**2 * np.sum(Phi12**2) * np.sum(adj**2):
            return ERR_SINGULAR
        Kf = np.linalg.solve(Phi12, np.eye(3))
        Kd = -np.linalg.solve(Phi12, Phi11)
        if not _finite(Kd, Kf):
            return ERR_RESULT
        st = {"n": float(n)} if self.model == "cwh" else {"omega_t": omega_t.copy()}
        st.update(T=float(T), Kd=Kd, Kf=Kf, theta=theta0.copy(), effort=0.0)
        self.state = st
        return OK

    def step(self, dt, x, xd, xf, xfd, obs=None, obs_v=None, P=None):
        """(status, dv (3,), tau (3,) for saa else None); zeros and an unchanged state on failure."""
        if self.state is None:
            raise RuntimeError("init() first")
        x, xd, xf, xfd = (_vec(a, (3,), nm) for a, nm in ((x, "x"), (xd, "xd"), (xf, "xf"), (xfd, "xfd")))
        if self.N > 0:
            obs, obs_v = _vec(obs, (self.N, 3), "obs"), _vec(obs_v, (self.N, 3), "obs_v")
        else:
            obs = obs_v = np.zeros((0, 3))
        if self.base == "apf":
            P = _vec(P, (3, 3), "P")
        elif P is not None:
            raise TypeError("P is for the APF only")
        uses_dt = not (self.model == "cwh" and self.base == "apf")
        dt = float(dt) if uses_dt else 0.0
        if not _finite(x, xd, xf, xfd, obs, obs_v, P, dt):
            return self._fail(ERR_NONFINITE)
        if uses_dt and dt <= 0:
            return self._fail(ERR_PERIOD)
        return self._step_apf(dt, x, xd, xf, xfd, obs, obs_v, P) if self.base == "apf" else \
            self._step_aapf(dt, x, xd, xf, xfd, obs, obs_v)

    def _step_apf(self, dt, x, xd, xf, xfd, obs, obs_v, P):
        Ps = 0.5 * (P + P.T)
        with np.errstate(all="ignore"):
            pd = _leading_minors_positive(Ps)
        if not pd:
            return self._fail(ERR_DOMAIN)
        eps = x - xf
        with np.errstate(all="ignore"):
            _, grad_r, _ = self.repulsive(x, obs)
            grad = Ps @ eps + grad_r
            phidot = self.apf_phi_dot(x, xd, xf, xfd, obs, obs_v, P)
            D = -self.k * grad - (xd - xfd)
            fire = self._fires(phidot, lambda: self.apf_phi_dot(x, xd + D, xf, xfd, obs, obs_v, P))
            dv, tau, de = self._impulse(fire, D, dt)
            effort = self.state["effort"] + de
        if not _finite(dv, tau, effort):
            return self._fail(ERR_RESULT)
        st = copy.deepcopy(self.state)
        st["effort"] = effort
        self.state = st
        return OK, dv, tau

    def _step_aapf(self, dt, x, xd, xf, xfd, obs, obs_v):
        theta = self.state["theta"]
        eps = x - xf
        W = W_of(theta, eps)
        WW = W @ W.T
        if np.linalg.norm(eps) <= self.handover_radius or \
                np.linalg.det(WW) <= self.rank_tol * (np.trace(WW) / 3.0) ** 3:
            return self._fail(HANDOVER)
        with np.errstate(all="ignore"):
            try:
                phidot = self.aapf_phi_dot(theta, x, xd, xf, xfd, obs, obs_v)
                _, grad_r, _ = self.repulsive(x, obs)
                D = -P_of(theta) @ eps - self.k * grad_r - (xd - xfd)
                fire = self._fires(phidot, lambda: self.aapf_phi_dot(theta, x, xd + D, xf, xfd, obs, obs_v))
                dv, tau, de = self._impulse(fire, D, dt)
                theta_new = self.propagate_theta(dt, x, xd + dv, xf, xfd, theta)
            except np.linalg.LinAlgError:
                return self._fail(ERR_RESULT)
        effort = self.state["effort"] + de
        if not _finite(dv, tau, effort, theta_new):
            return self._fail(ERR_RESULT)
        st = copy.deepcopy(self.state)
        st.update(theta=theta_new, effort=effort)
        self.state = st
        return OK, dv, tau


def theta_ode_solve_ivp(law: NumpyLaw, dt, x, xd, xf, xfd, theta, *, full: bool = False):
    """theta(dt) of the coasting + (6-3) ODE from (x, xd, theta), by DOP853 (rtol 1e-12,
    atol 1e-14), without the projection. ``xd`` is the velocity after the impulse. ``full``: return
    the solve_ivp result (dense output) instead."""
    z0 = np.concatenate([np.asarray(x, float), np.asarray(xd, float), np.asarray(theta, float)])
    sol = solve_ivp(law.coast_theta_rhs(xf, xfd), (0.0, float(dt)), z0, method="DOP853", rtol=1e-12, atol=1e-14,
                    dense_output=full)
    if not sol.success:
        raise RuntimeError(sol.message)
    return sol if full else sol.y[6:, -1]
