"""Chaser actuator models of dissertation section 3.2 (docs/departures.md A8, B12): thrusters and reaction wheels.

Everything here is NumPy; the plant integrator (issue 5) carries the actuator states.

Thrusters (section 3.2.1; limits Table 8-4)
-----------------------------------------------------------------------------------------
Six one-directional jets through the centre of mass, body force ``F = L1 f`` with ``f >= 0``::

    L1 = [[1,-1,0,0,0,0],[0,0,1,-1,0,0],[0,0,0,0,1,-1]]      (L2 = 0: no moment)

Units: forces in newtons, body frame. The limits are stored as in the dissertation's table and converted
with the chaser mass: Table 8-4 gives ``f_max = sqrt(3)`` and ``f_db = 0.01`` in m/s^2 (per unit
mass), section 3.2.1 gives the same numbers in N. The default follows Table 8-4,
the table of the chapter 8 runs (``per_unit_mass=True``, ``mass = 100 kg``: ``f_max = 173.2 N``,
``f_db = 1 N`` per jet); ``per_unit_mass=False`` reads them as newtons. Mass enters nowhere else.

Command path, in this order (Figures 3-5 and 3-7)::

    F_cmd --allocate--> min-norm f = L1' (L1 L1')^-1 F_cmd  --fix-up--> f*  (both in `allocate`)
          --shape-->    per jet: f*_i > f_max -> f_max ; f*_i < f_db -> 0 ; else f*_i
          --delay-->    the shaped command applies from t_k + 1 ms (right-continuous)
          --lag-->      d f_act / dt = 100 (f_cmd_delayed - f_act)      (G(s) = 100/(s+100))
    body force = L1 f_act

Because ``f_db < f_max`` the saturation and deadband cases of the three-part switch are disjoint,
so their relative order does not matter; both act after the fix-up and before the delay.

Reaction wheels (section 3.2.2; Table 3-1, Table 8-4)
-----------------------------------------------------------------------------------------------
Three wheels, spin axes along the body axes, wheel momentum ``h = I_fw Omega`` (body frame,
``Omega`` the wheel speeds relative to the body). The body's angular momentum is
``H = J omega + h`` (J without the wheels, eq. 3-3), so the wheels' torque on the body is
``tau_w = -dh/dt - omega x h`` with ``dh/dt = I_fw dOmega/dt``. Sign convention: a commanded
body torque ``tau_c`` is realised by the motor torque on the wheels ``tau_m = -tau_c - omega x h``
(the ``omega x h`` feed-forward of the dissertation's ``dOmega/dt = I^-1 [-tau_comm + ... - omega x h]``),
and the wheels obey ::

    I_fw dOmega/dt = tau_m - tau_f(Omega),    tau_f = c_c s(Omega) + c_v Omega

friction *opposing the wheel's rotation* (it is internal: the body receives ``+tau_f``).
``s`` is ``tanh(Omega / w)`` with ``w = friction_width = 1e-3 rad/s`` (smooth, for an adaptive
integrator; it differs from sign by ``2 exp(-2|Omega|/w)``, i.e. only below a few mrad/s), or the
exact ``sign`` when ``friction_width = 0``. Then ``dOmega/dt`` is clipped to ``+-accel_max`` and,
at ``|Omega_i| >= speed_max``, an outward ``dOmega_i/dt`` is set to 0 (the wheel holds its speed,
the body gets nothing on that axis). The body torque is computed from the limited ``dOmega/dt``,
so angular momentum ``J omega + h`` is conserved exactly whatever limit is active.

Speed limit: 524 rad/s (Table 3-1). Table 8-4 prints "5000 rad/s"; 524 rad/s is 5004 rpm, so the
5000 is read as rpm with a wrong unit. ``WheelConfig(speed_max=...)`` changes it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Thruster configuration matrix L1 (section 3.2.1): F_body = L1 f.
L1 = np.array(
    [[1.0, -1.0, 0.0, 0.0, 0.0, 0.0],
     [0.0, 0.0, 1.0, -1.0, 0.0, 0.0],
     [0.0, 0.0, 0.0, 0.0, 1.0, -1.0]]
)
#: Min-norm pseudo-inverse L1' (L1 L1')^-1 (= L1' / 2 for this L1).
L1_PINV = L1.T @ np.linalg.inv(L1 @ L1.T)


# --------------------------------------------------------------------------------------------
# configurations


@dataclass(frozen=True)
class ThrusterConfig:
    """Reaction-jet parameters.

    f_max, f_db
        Saturation and deadband per jet: sqrt(3) and 0.01, Table 8-4
        ("f_max sqrt(3) m/s2, f_db 0.01 m/s2"); section 3.2.1 states the same
        numbers in N. ``per_unit_mass=True`` (default) reads them as m/s^2 and multiplies by
        ``mass``; ``False`` reads them as newtons.
    mass
        Chaser mass m_c = 100 kg, Table 8-4. Used only to convert the limits.
    delay
        Transport delay 1 ms, section 3.2.1 (Figure 3-5).
    bandwidth
        Lag pole of G(s) = 100/(s+100), rad/s, section 3.2.1.
    """

    f_max: float = math.sqrt(3.0)
    f_db: float = 0.01
    per_unit_mass: bool = True
    mass: float = 100.0
    delay: float = 1e-3
    bandwidth: float = 100.0

    def __post_init__(self):
        if not (0.0 <= self.f_db < self.f_max):
            raise ValueError("thrusters: need 0 <= f_db < f_max")
        if self.mass <= 0.0 or self.delay < 0.0 or self.bandwidth <= 0.0:
            raise ValueError("thrusters: need mass > 0, delay >= 0, bandwidth > 0")

    @property
    def f_max_newton(self) -> float:
        """Saturation per jet in N."""
        return self.f_max * (self.mass if self.per_unit_mass else 1.0)

    @property
    def f_db_newton(self) -> float:
        """Deadband per jet in N."""
        return self.f_db * (self.mass if self.per_unit_mass else 1.0)


@dataclass(frozen=True)
class WheelConfig:
    """Reaction-wheel parameters (three identical wheels on the body axes).

    inertia
        I_fw,i = 0.625 kg m^2, Table 3-1.
    coulomb
        tau_c = 7.06e-4 N m, Table 3-1.
    viscous
        tau_v = 1.16e-5 N m/(rad/s), Table 3-1.
    accel_max
        |dOmega/dt| <= 100 rad/s^2, Table 3-1 and Table 8-4.
    speed_max
        |Omega| <= 524 rad/s, Table 3-1. Table 8-4 prints
        5000 "rad/s", read here as 5000 rpm (= 523.6 rad/s).
    friction_width
        Not in the dissertation: width w (rad/s) of the smooth Coulomb sign tanh(Omega/w); 0 gives the
        exact sign (then the integrator should stop at wheel-speed zero crossings).
    gyro_feedforward
        Include ``-omega x h`` in the motor torque when omega is supplied.
    friction_feedforward
        Not in the dissertation's plant: add the friction estimate to the motor torque (perfect
        compensation). Off by default, so a zero command lets the wheels spin down.
    """

    inertia: float = 0.625
    coulomb: float = 7.06e-4
    viscous: float = 1.16e-5
    accel_max: float = 100.0
    speed_max: float = 524.0
    friction_width: float = 1e-3
    gyro_feedforward: bool = True
    friction_feedforward: bool = False

    def __post_init__(self):
        if self.inertia <= 0.0 or self.accel_max <= 0.0 or self.speed_max <= 0.0:
            raise ValueError("wheels: need inertia, accel_max, speed_max > 0")
        if self.coulomb < 0.0 or self.viscous < 0.0 or self.friction_width < 0.0:
            raise ValueError("wheels: need coulomb, viscous, friction_width >= 0")


# --------------------------------------------------------------------------------------------
# thrusters


def min_norm(F_body) -> np.ndarray:
    """Minimum-norm jet forces f = L1' (L1 L1')^-1 F (may be negative)."""
    return L1_PINV @ np.asarray(F_body, dtype=float).reshape(3)


def fixup(f) -> np.ndarray:
    """One-direction fix-up of section 3.2.1, exactly as stated::

        f*_{2i-1} = f_{2i-1} + |f_{2i}|   if f_{2i-1} >= 0 and f_{2i} <= 0, else 0
        f*_{2i}   = f_{2i}   + |f_{2i-1}| if f_{2i} >= 0 and f_{2i-1} <= 0, else 0

    On a min-norm solution (f_{2i} = -f_{2i-1}) this gives (max(F_i, 0), max(-F_i, 0)).
    """
    f = np.asarray(f, dtype=float).reshape(6)
    out = np.zeros(6)
    a, b = f[0::2], f[1::2]                     # f_{2i-1}, f_{2i} (1-based)
    out[0::2] = np.where((a >= 0.0) & (b <= 0.0), a + np.abs(b), 0.0)
    out[1::2] = np.where((b >= 0.0) & (a <= 0.0), b + np.abs(a), 0.0)
    return out


def allocate(F_body) -> np.ndarray:
    """Body force (N) -> six non-negative jet forces (N): min-norm, then the fix-up. No limits."""
    return fixup(min_norm(F_body))


def shape(f, config: ThrusterConfig | None = None) -> np.ndarray:
    """Three-part switch of Figure 3-7 per jet (applied after `allocate`, before the delay):
    f_i > f_max -> f_max; f_i < f_db -> 0; otherwise f_i. Limits in N from `config`."""
    cfg = config or ThrusterConfig()
    f = np.asarray(f, dtype=float).reshape(6)
    fmax, fdb = cfg.f_max_newton, cfg.f_db_newton
    return np.where(f > fmax, fmax, np.where(f < fdb, 0.0, f))


class ThrusterBank:
    """Six jets with delay and lag; the lag state ``f_act`` (6,) is carried by the integrator.

    ``command(t, F_body)`` (N, body frame) is called at control instants in non-decreasing t;
    the shaped jet command applies from ``t + delay`` on (right-continuous: at exactly
    ``t + delay`` the new value is in effect). ``next_switch_time(t)`` is the first pending
    application time strictly after t (``inf`` if none): integrate to it, restart there, and no
    switch is missed. ``f_act`` is continuous; only its derivative jumps at a switch.

    ``ideal=True``: no allocation constraints, limits, delay or lag; ``force`` returns the last
    commanded body force exactly from the command instant on, ``derivative`` is zero.
    """

    def __init__(self, config: ThrusterConfig | None = None, ideal: bool = False):
        self.config = config or ThrusterConfig()
        self.ideal = bool(ideal)
        self.reset()

    def reset(self) -> None:
        # history of (t_apply, f_cmd (6,)) sorted by t_apply; the jets start commanded to zero
        self._hist: list[tuple[float, np.ndarray]] = [(-math.inf, np.zeros(6))]
        self._F_ideal: list[tuple[float, np.ndarray]] = [(-math.inf, np.zeros(3))]
        self._t_last = -math.inf

    @staticmethod
    def initial_state() -> np.ndarray:
        """Lag state at rest (all jets off)."""
        return np.zeros(6)

    def command(self, t: float, F_body) -> np.ndarray:
        """Issue a body-force command at time t. Returns the shaped jet command (6,) (N) that
        will apply from t + delay (ideal mode: the body force itself, applying from t)."""
        t = float(t)
        if t < self._t_last:
            raise ValueError(f"thrusters: command at t={t} before the previous one at {self._t_last}")
        self._t_last = t
        F = np.asarray(F_body, dtype=float).reshape(3).copy()
        if self.ideal:
            self._F_ideal = [e for e in self._F_ideal if e[0] < t][-1:] + [(t, F)]
            return F
        f = shape(allocate(F), self.config)
        t_app = t + self.config.delay
        # entries already in effect at t: only the latest still matters (integration has reached t)
        live = [e for e in self._hist if e[0] <= t][-1:]
        pending = [e for e in self._hist if t < e[0] < t_app]
        self._hist = live + pending + [(t_app, f)]
        return f.copy()

    def commanded(self, t: float) -> np.ndarray:
        """Delayed jet command (6,) in effect at time t (the lag's input)."""
        cur = self._hist[0][1]
        for t_app, f in self._hist:
            if t_app <= t:
                cur = f
            else:
                break
        return cur

    def pending(self) -> list[tuple[float, np.ndarray]]:
        """Copy of the (application time, jet command) history, oldest first."""
        return [(ta, f.copy()) for ta, f in self._hist]

    def derivative(self, t: float, f_act) -> np.ndarray:
        """d f_act/dt = bandwidth (f_cmd(t - delay) - f_act); zero in ideal mode."""
        f_act = np.asarray(f_act, dtype=float)
        if self.ideal:
            return np.zeros_like(f_act)
        return self.config.bandwidth * (self.commanded(t) - f_act)

    def force(self, f_act, t: float | None = None) -> np.ndarray:
        """Body force (N) = L1 f_act. Ideal mode: the body force commanded last at or before t
        (the last command if t is None), exactly."""
        if self.ideal:
            if t is None:
                return self._F_ideal[-1][1].copy()
            return [F for tc, F in self._F_ideal if tc <= t][-1].copy()
        return L1 @ np.asarray(f_act, dtype=float).reshape(6)

    def next_switch_time(self, t: float) -> float:
        """First time > t at which the delayed command changes (``inf`` if none pending)."""
        if self.ideal:
            return math.inf
        for t_app, _ in self._hist:
            if t_app > t:
                return t_app
        return math.inf


# --------------------------------------------------------------------------------------------
# reaction wheels


class ReactionWheels:
    """Three body-axis wheels; the state ``Omega`` (3,) rad/s is carried by the integrator.

    ``omega`` (body rate, rad/s) is optional in every call; without it the gyroscopic terms
    ``omega x h`` are zero. With it, ``body_torque`` is the complete wheel torque on the body
    ``-I_fw dOmega/dt - omega x h`` for Euler's equation ``J domega/dt + omega x J omega =
    tau_ext + body_torque`` (J without the wheels): do not add ``-omega x h`` again.

    ``ideal=True``: ``body_torque`` is exactly ``tau_c``; the wheels still integrate the
    momentum that realises it (no friction, no limits), ``dOmega/dt = (-tau_c - omega x h)/I_fw``.
    """

    def __init__(self, config: WheelConfig | None = None, ideal: bool = False):
        self.config = config or WheelConfig()
        self.ideal = bool(ideal)

    @staticmethod
    def initial_state() -> np.ndarray:
        return np.zeros(3)

    def momentum(self, Omega) -> np.ndarray:
        """h = I_fw Omega (N m s, body frame)."""
        return self.config.inertia * np.asarray(Omega, dtype=float)

    def friction(self, Omega) -> np.ndarray:
        """tau_f = c_c s(Omega) + c_v Omega (on the wheel, opposing it)."""
        c = self.config
        Om = np.asarray(Omega, dtype=float)
        s = np.tanh(Om / c.friction_width) if c.friction_width > 0.0 else np.sign(Om)
        return c.coulomb * s + c.viscous * Om

    def _gyro(self, Omega, omega) -> np.ndarray:
        if omega is None:
            return np.zeros(3)
        return np.cross(np.asarray(omega, dtype=float), self.momentum(Omega))

    def motor_torque(self, Omega, tau_c, omega=None) -> np.ndarray:
        """Motor torque on the wheels realising tau_c: -tau_c [- omega x h] [+ tau_f]."""
        c = self.config
        tm = -np.asarray(tau_c, dtype=float)
        if c.gyro_feedforward:
            tm = tm - self._gyro(Omega, omega)
        if c.friction_feedforward:
            tm = tm + self.friction(Omega)
        return tm

    def derivative(self, Omega, tau_c, omega=None) -> np.ndarray:
        """dOmega/dt (rad/s^2) with friction, acceleration clip and speed limit."""
        c = self.config
        Om = np.asarray(Omega, dtype=float)
        if self.ideal:
            return (-np.asarray(tau_c, dtype=float) - self._gyro(Om, omega)) / c.inertia
        raw = (self.motor_torque(Om, tau_c, omega) - self.friction(Om)) / c.inertia
        acc = np.clip(raw, -c.accel_max, c.accel_max)
        acc = np.where((Om >= c.speed_max) & (acc > 0.0), 0.0, acc)
        acc = np.where((Om <= -c.speed_max) & (acc < 0.0), 0.0, acc)
        return acc

    def body_torque(self, Omega, tau_c, omega=None) -> np.ndarray:
        """Torque of the wheels on the body (N m): -I_fw dOmega/dt - omega x h; ideal: tau_c."""
        if self.ideal:
            return np.asarray(tau_c, dtype=float).copy()
        return -self.config.inertia * self.derivative(Omega, tau_c, omega) - self._gyro(Omega, omega)

    def speed_events(self, index: int = 0, Omega=None):
        """solve_ivp events for the wheels reaching |Omega_i| = speed_max, for a state vector
        whose entries ``index .. index+2`` are Omega. Terminal, on increasing |Omega_i|. Wheels
        already at the limit in ``Omega`` (the state at the segment start) get no event (its
        function would sit at zero); after an event, restart from `clip_speed` of the state."""
        s = self.config.speed_max
        Om = np.zeros(3) if Omega is None else np.asarray(Omega, dtype=float)
        out = []
        for k in range(3):
            if abs(Om[k]) >= s:
                continue

            def ev(t, y, k=k):
                return s - abs(y[index + k])

            ev.terminal = True
            ev.direction = -1.0
            out.append(ev)
        return out

    def clip_speed(self, Omega, rtol: float = 1e-9) -> np.ndarray:
        """Omega clipped to +-speed_max, and put on the limit when within ``rtol`` of it: the
        event that stopped the integration is located only to the root finder's tolerance, so
        the wheel may stop a hair short of the limit; left there, it would keep its event armed
        and trigger it again at once, restart after restart."""
        s = self.config.speed_max
        Om = np.clip(np.asarray(Omega, dtype=float), -s, s)
        return np.where(np.abs(Om) >= s * (1.0 - rtol), np.sign(Om) * s, Om)
