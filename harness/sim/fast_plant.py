"""The fast plant: the physics of ``apogen.harness.sim.plant_model.Plant`` (the reference, which
stays as it is), integrated in compiled C. A drop-in ``Plant`` subclass: same state vector,
same commands, same relative states; ``advance`` and ``rhs`` are replaced.

What is done, and why
---------------------
The reference spends half of an apf run in the environment (brahe calls and the rigid-body
derivative in Python floats) and a third in the actuator models, and its DOP853 is held to steps
of a few hundredths of a second by the thrusters' lag pole (100 s^-1). Three changes:

1. **The thrusters' lag is solved, not integrated.** Between two switches of the delayed,
   shaped jet command ``f_cmd`` (allocation, fix-up, saturation and deadband all act on the
   command before the delay and the lag, as in ``ThrusterBank``) the lag ``df/dt = b (f_cmd - f)``
   has the exact solution ``f(t) = f_cmd + (f(t_s) - f_cmd) exp(-b (t - t_s))``. The six lag
   states leave the integrated vector, and with them the stiffness: the body force is an
   explicit function of time ``L1 f(t)`` inside the derivative (the integrator still resolves
   the exponential just after a switch, with short steps there only). The lag states in
   ``y`` are set from the closed form at the end of every segment, and the delivered delta-v
   ``int |L1 f| dt / m`` is integrated in closed form too (each body-axis component is
   ``c + d exp(-b tau)``, monotone, so it changes sign at most once, at a known instant).
2. **The derivative and the integrator are C**, built with cffi (``apogen.harness.sim.fast_csrc``;
   numba is not a dependency of the project and a C extension needs nothing new). The
   integrator is scipy's DOP853 (its tableau printed from scipy's own coefficients, its error
   norm and step-size control), with the reference's rtol and atol, so the two plants take
   comparable steps and agree to well below a centimetre. The zonal gravity J2..J6 is the SymPy
   gradient of the zonal potential printed as C. Every other term is the reference's formula
   in C; the tests compare each term with the reference (and brahe) to round-off.
3. **The ephemerides are batched.** brahe (the truth) gives the Sun's and the Moon's positions
   at the start, the middle and the end of every integration chunk (a segment between thruster
   switches, at most ``EPHEMERIS_CHUNK_S`` = 20 s long); the derivative uses the quadratic
   through the three. The interpolation error is bounded by ``h^3 max|r'''| / (9 sqrt 3)`` with
   h half the chunk: for the Moon (|r'''| ~ n^3 a = 7e-9 m/s^3) 4e-6 m over 20 s, i.e. 1e-14 of
   its distance. brahe's own positions jitter more than that from one evaluation to the next
   (0.2 m of the Sun's 1.5e11 m, 1.6e-12, measured), so the interpolant stays within 5e-12 of
   brahe's values; the third-body accelerations equal the reference's within 1e-12 of
   mu_b/|R_b|^2 and the shadow is identical (``tests/test_fast_plant.py``).

Saturation without chattering. The wheels' speed limit is not an integration event (in the
reference a wheel on its limit restarted the integrator again and again; 9 s of a 1.5 rad/s
spin-up took 19 CPU minutes). Here the limit acts inside the derivative exactly as in
``ReactionWheels.derivative`` (an outward wheel acceleration at or beyond the limit is zero, and
the body torque is computed from the limited acceleration), and after every accepted step a
wheel that overshot the limit by the local error is put back on it with the momentum it loses
given to the body, so ``J w + h`` is unchanged to round-off. The accelerations are clipped in the
derivative too; the adaptive step shrinks once at each kink and grows again.

Budget. ``FastPlant(..., budget_s=...)`` bounds the wall time of all ``advance`` calls of one
plant; past it ``advance`` raises ``PlantOverBudget`` (an ``ApogenError``) with the simulated time
reached, and a run is never left hanging. The C integrator also stops after ``max_steps`` steps.

Not supported (a clear ``FastPlantUnsupported`` error): the conical shadow model and the
``attitude_law`` hook (a Python callable inside the derivative); use the reference plant there.
"""
from __future__ import annotations

import math
import time

import brahe as bh
import numpy as np

from apogen.errors import ApogenError
from apogen.harness.sim.actuators import L1
from apogen.harness.sim.env_config import _epoch0
from apogen.harness.sim.plant_model import C_EIG, K_EIG, Plant

#: longest stretch integrated with one quadratic Sun/Moon interpolation, s
EPHEMERIS_CHUNK_S = 20.0


class PlantOverBudget(ApogenError):
    """A run of the fast plant exceeded its wall-time budget (``FastPlant.budget_s``)."""

    prefix = "over budget: "


class FastPlantUnsupported(ApogenError):
    """A model option the fast plant does not implement (use the reference plant)."""


def _effort_integral(c, d, lam, T):
    """int_0^T sum_i |c_i + d_i exp(-lam tau)| dtau, exactly (each term changes sign at most once)."""
    total = 0.0
    decay = (1.0 - math.exp(-lam * T)) / lam

    def G(ci, di, tau):
        return ci * tau + di * (1.0 - math.exp(-lam * tau)) / lam

    for ci, di in zip(c, d):
        if di == 0.0 or ci == 0.0 or (ci > 0.0) == (di > 0.0):
            total += abs(ci * T + di * decay)
            continue
        ratio = -ci / di  # exp(-lam tau*) at the sign change
        if math.exp(-lam * T) < ratio < 1.0:
            ts = -math.log(ratio) / lam
            g1 = G(ci, di, ts)
            total += abs(g1) + abs(ci * T + di * decay - g1)
        else:
            total += abs(ci * T + di * decay)
    return total


class FastPlant(Plant):
    """``Plant`` with the derivative and the integrator in C (see the module docstring).

    ``budget_s``: wall-clock seconds all ``advance`` calls may take together (None: no limit).
    ``max_steps``: integrator steps per segment before it gives up (a guard; never reached in
    the chapter 8.2 scenarios)."""

    def __init__(self, sc, ideal: bool = False, cfg=None, budget_s: float | None = None,
                 max_steps: int = 5_000_000):
        super().__init__(sc, ideal=ideal, cfg=cfg)
        from apogen.harness.sim.fast_csrc import build

        if self.cfg.shadow != "cylindrical":
            raise FastPlantUnsupported("the fast plant implements the cylindrical shadow only "
                                       "(use --plant reference for the conical one)")
        if budget_s is not None and not (budget_s > 0.0):
            raise ValueError(f"budget_s must be > 0 s, got {budget_s!r}")
        self.budget_s = budget_s
        self.max_steps = int(max_steps)
        self.wall_used = 0.0
        self._ffi, self._lib = build()
        self._p = self._ffi.new("fp_params *")
        self._eph_cache: dict[float, tuple] = {}
        self._fill_params()
        n = self.i_f
        self._n = n + 3  # bodies + wheels
        self._yr = self._ffi.new("double[]", self._n)
        self._atol_r = self._ffi.new("double[]", list(self.atol[:n]) + list(self.atol[self.i_w:self.i_w + 3]))
        self._hbuf = self._ffi.new("double *", 0.0)
        self._nst = self._ffi.new("long *", 0)
        self._last_cmd = None
        self.nsteps = 0

    # -- parameters -----------------------------------------------------------------------------
    def _fill_params(self):
        p, cfg, body = self._p, self.cfg, self.body
        d = cfg._d
        p.mu, p.re = cfg.mu, cfg.r_earth
        deg = int(cfg.zonal_degree)
        for k in range(5):
            p.j[k] = d["j"][k] if k + 2 <= deg else 0.0
        p.mu_sun, p.mu_moon, p.omega_e, p.p_srp, p.au = cfg.mu_sun, cfg.mu_moon, cfg.omega_earth, cfg.p_srp, bh.AU
        p.srp_inv_sq = int(bool(cfg.srp_inverse_square))
        p.drag, p.srp, p.sun, p.moon = int(cfg.drag), int(cfg.srp), int(cfg.sun), int(cfg.moon)
        p.gg, p.aero_torque, p.solar_torque = int(cfg.gravity_gradient), int(cfg.aero_torque), int(cfg.solar_torque)
        p.geodetic = int(cfg.altitude_model == "geodetic")
        for k in range(6):
            p.cd[k], p.cr[k] = d["cd"][k], d["cr"][k]
            for m in range(3):
                p.rel[3 * k + m] = d["rel"][k][m]
        if len(d["h0"]) > 64:
            raise FastPlantUnsupported("the fast plant takes an atmosphere table of at most 64 rows")
        p.n_atm = len(d["h0"])
        for k, (h0, r0, H) in enumerate(zip(d["h0"], d["rho0"], d["H"])):
            p.h0[k], p.rho0[k], p.H[k] = h0, r0, H
        p.wgs_a, p.wgs_f = bh.WGS84_A, bh.WGS84_F
        p.mass, p.side = body.mass, body.side
        for k in range(9):
            p.J[k] = body._d["J"][k // 3][k % 3]
            p.Ji[k] = body._d["Ji"][k // 3][k % 3]
        p.has_obs, p.ideal = int(self.has_obs), int(self.ideal)
        for k in range(4):
            p.qref[k] = self._q_ref[k]
        p.keig, p.ceig = K_EIG, C_EIG
        wc = self.wheels.config
        p.fw_I, p.fw_cc, p.fw_cv, p.fw_amax, p.fw_smax, p.fw_width = (
            wc.inertia, wc.coulomb, wc.viscous, wc.accel_max, wc.speed_max, wc.friction_width)
        if not wc.gyro_feedforward:
            raise FastPlantUnsupported("the fast plant models the wheels with the gyroscopic feed-forward")
        p.fw_ff = int(wc.friction_feedforward)
        self.sync_actuators()
        p.lam = self.bank.config.bandwidth
        p.t_seg = 0.0
        self._set_ephemeris(0.0, 1.0)

    def sync_actuators(self) -> None:
        """Copy into the C parameters what a caller may have replaced after construction (as the
        reference plant reads them at every derivative): the inertia the attitude hold assumes
        (``_J``), the attitude it holds (``_q_ref``) and the wheels' per-wheel friction factors
        (``wheels.friction_scale``, default 1). The jets' force matrix (``bank.matrix``, default L1)
        is read at every thrust segment."""
        p = self._p
        for k in range(9):
            p.Jh[k] = self._J[k // 3][k % 3]
        for k in range(4):
            p.qref[k] = self._q_ref[k]
        scale = getattr(self.wheels, "friction_scale", (1.0, 1.0, 1.0))
        for k in range(3):
            p.fw_scale[k] = float(scale[k])

    def _ephem_at(self, t: float):
        hit = self._eph_cache.get(t)
        if hit is None:
            epc = _epoch0(self.cfg.epoch_utc) + float(t)
            hit = (bh.sun_position(epc).tolist(), bh.moon_position(epc).tolist())
            if len(self._eph_cache) > 8:
                self._eph_cache.clear()
            self._eph_cache[t] = hit
        return hit

    def _set_ephemeris(self, ta: float, tb: float):
        """Quadratic Sun/Moon interpolation over [ta, tb] through brahe at ta, the middle, tb."""
        p = self._p
        need = self.cfg.sun or self.cfg.srp or self.cfg.moon
        h = 0.5 * (tb - ta)
        p.eph_t0, p.eph_h = ta, h
        if not need:
            return
        for k, t in enumerate((ta, ta + h, tb)):
            s, m = self._ephem_at(t)
            for i in range(3):
                p.sun3[3 * k + i] = s[i]
                p.moon3[3 * k + i] = m[i]

    def _set_thrust(self, t: float):
        """The body force on the segment from t: Fc + Fd exp(-b (tau - t))."""
        p = self._p
        if self.ideal:
            F = self.bank.force(None, t)
            for k in range(3):
                p.Fc[k], p.Fd[k] = float(F[k]), 0.0
            return F, None
        fcmd = self.bank.commanded(t)
        f0 = self.y[self.i_f:self.i_f + 6]
        M = getattr(self.bank, "matrix", L1)  # a dispersed bank's jet directions and scales
        Fc, Fd = M @ fcmd, M @ (f0 - fcmd)
        for k in range(3):
            p.Fc[k], p.Fd[k] = float(Fc[k]), float(Fd[k])
        p.t_seg = t
        return Fc, (fcmd, f0, Fd)

    # -- state packing ---------------------------------------------------------------------------
    def _pack(self, y):
        n = self.i_f
        buf = self._yr
        vals = y[:n].tolist() + y[self.i_w:self.i_w + 3].tolist()
        for i, v in enumerate(vals):
            buf[i] = v

    def _unpack(self, y):
        n = self.i_f
        arr = np.frombuffer(self._ffi.buffer(self._yr, self._n * 8), dtype=np.float64)
        y[:n] = arr[:n]
        y[self.i_w:self.i_w + 3] = arr[n:n + 3]

    # -- the derivative (for tests and diagnostics) ------------------------------------------------
    def rhs(self, t, y):
        """dy/dt of the full state vector as the reference's ``Plant.rhs`` gives it, from the C
        derivative (lag states: b (f_cmd - f_act); effort: |F_body|_1 / m, F_body = bank.force(f_act))."""
        y = np.asarray(y, float)
        self._set_ephemeris(t - 0.5, t + 0.5)
        p = self._p
        f_act = y[self.i_f:self.i_f + 6]
        if self.ideal:
            F = self.bank.force(None, t)
            for k in range(3):
                p.Fc[k], p.Fd[k] = float(F[k]), 0.0
        else:
            F = self.bank.force(f_act, t)
            for k in range(3):
                p.Fc[k], p.Fd[k] = float(F[k]), 0.0
            p.t_seg = t
        self._pack(y)
        out_r = self._ffi.new("double[]", self._n)
        self._lib.fp_rhs(p, float(t), self._yr, out_r)
        dr = np.frombuffer(self._ffi.buffer(out_r, self._n * 8), dtype=np.float64).copy()
        out = np.zeros_like(y)
        out[:self.i_f] = dr[:self.i_f]
        out[self.i_w:self.i_w + 3] = dr[self.i_f:]
        out[self.i_f:self.i_f + 6] = self.bank.derivative(t, f_act)
        out[self.i_e] = float(np.abs(F).sum()) / self.m
        self.nfev = int(p.nfev)
        return out

    def environment(self, t, y13):
        """The environment terms of the C derivative at (t, y13), keyed as
        ``apogen.harness.sim.environment.environment`` (Sun and Moon interpolated over t +- 0.5 s)."""
        self._set_ephemeris(t - 0.5, t + 0.5)
        yb = self._ffi.new("double[]", [float(v) for v in y13])
        out = self._ffi.new("double[]", 42)
        self._lib.fp_env(self._p, float(t), yb, out)
        o = np.frombuffer(self._ffi.buffer(out, 42 * 8), dtype=np.float64).copy()
        return dict(a_gravity=o[0:3], a_sun=o[3:6], a_moon=o[6:9], a_drag=o[9:12], a_srp=o[12:15],
                    tau_gg=o[15:18], tau_aero=o[18:21], tau_srp=o[21:24], rho=float(o[24]),
                    altitude=float(o[25]), illumination=float(o[26]))

    # -- distances between the commands -----------------------------------------------------------
    def watch_distances(self, pairs):
        """As ``Plant.watch_distances``, in the C integrator, at no extra derivative evaluation:
        after every accepted step the quintic Hermite of the separation through the positions,
        velocities and accelerations at the step's two ends (error h^6 / 46080 max |d^(6)|; measured
        within 1e-12 m (coasting) to 3e-10 m (through the jets' lag transients) of a fine
        integration), sampled at ``WATCH_SUB`` points, with the root of d . d' where a minimum lies
        inside. At most two pairs."""
        super().watch_distances(pairs)
        if len(self._watch) > 2:
            raise ValueError(f"the fast plant watches at most two pairs of bodies, got {len(self._watch)}")
        p = self._p
        p.n_watch = len(self._watch)
        for k, (i, j) in enumerate(self._watch):
            p.watch_a[k], p.watch_b[k] = i, -1 if j is None else j
            p.watch_min[k], p.watch_t[k] = self.min_distance[k], self.min_distance_t[k]

    # -- integration -------------------------------------------------------------------------------
    def advance(self, t1, method="DOP853"):
        """Integrate to t1 in C, split at every thruster switch and every EPHEMERIS_CHUNK_S."""
        if self.attitude_law is not None:
            raise FastPlantUnsupported("the fast plant has no attitude_law hook (use the reference plant)")
        if method != "DOP853":
            raise FastPlantUnsupported(f"the fast plant integrates with DOP853 only, not {method!r}")
        t1 = float(t1)
        w0 = time.perf_counter()
        p = self._p
        self.sync_actuators()
        try:
            while self.t < t1 - 1e-12:
                ta = self.t
                tsw = self.bank.next_switch_time(ta)
                tb = min(tsw, t1, ta + EPHEMERIS_CHUNK_S)
                cmd_now = self.bank.commanded(ta) if not self.ideal else self.bank.force(None, ta)
                if self._last_cmd is None or not np.array_equal(cmd_now, self._last_cmd):
                    self._hbuf[0] = 0.0  # the thrust changed here: a fresh first step
                self._last_cmd = cmd_now
                Fc, lag = self._set_thrust(ta)
                self._set_ephemeris(ta, tb)
                self._pack(self.y)
                deadline = 0.0
                if self.budget_s is not None:
                    deadline = time.monotonic() + (self.budget_s - self.wall_used - (time.perf_counter() - w0))
                    if deadline <= time.monotonic():
                        self._over(t1, w0)
                st = self._lib.fp_integrate(p, ta, tb, self._yr, self._n, self._atol_r, float(self.sc.rtol),
                                            deadline, self.max_steps, self._hbuf, self._nst)
                self.nsteps += int(self._nst[0])
                if st == 2:
                    self._over(t1, w0)
                if st != 0:
                    why = {1: "step size too small", 3: f"more than {self.max_steps} steps", 4: "state too long"}
                    raise RuntimeError(f"fast plant: integration failed at t = {ta:g} s: {why.get(st, st)}")
                self._unpack(self.y)
                T = tb - ta
                if self.ideal:
                    self.y[self.i_e] += float(np.abs(Fc).sum()) / self.m * T
                else:
                    fcmd, f0, Fd = lag
                    lam = p.lam
                    self.y[self.i_f:self.i_f + 6] = fcmd + (f0 - fcmd) * math.exp(-lam * T)
                    self.y[self.i_e] += _effort_integral(Fc.tolist(), Fd.tolist(), lam, T) / self.m
                self.t = tb
                q = self.y[self.i_c + 6:self.i_c + 10]
                self.y[self.i_c + 6:self.i_c + 10] = q / np.linalg.norm(q)
        finally:
            self.wall_used += time.perf_counter() - w0
            self.nfev = int(p.nfev)
            for k in range(len(self._watch)):
                self.min_distance[k], self.min_distance_t[k] = p.watch_min[k], p.watch_t[k]

    def _over(self, t1, w0):
        used = self.wall_used + time.perf_counter() - w0
        raise PlantOverBudget(f"the plant reached t = {self.t:g} s of {t1:g} s within its {self.budget_s:g} s "
                              f"wall-time budget ({used:.1f} s used)")
