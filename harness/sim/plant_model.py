"""The plant's dynamics: target, chaser and optional obstacle as rigid bodies
(``apogen.harness.sim.environment``) in one state vector (target absolute, the others' translation
as ECI differences from it, then thruster lag states, wheel speeds and delivered delta-v), the
chaser's thrusters and wheels (``apogen.harness.sim.actuators``) with its continuous eigenaxis
attitude hold, the derivative ``Plant.rhs`` and ``Plant.advance``, which integrates between
thrust commands with solve_ivp, split at every thruster switch and wheel speed-limit event.

Hooks for flying a planned trajectory (``apogen.harness.ocp.tracking``), both off by default so
that every existing run is unchanged: ``Plant.attitude_law``, a callable ``(t, q, w) -> tau_c``
(body, N m) that replaces the fixed-reference hold inside the derivative (a time-varying
reference, a torque feed-forward); ``attitude_torque(q, w, q_ref)`` with another reference; and
``command_force_eci``, a thrust command given in ECI. For campaigns, ``Plant.watch_distances``
tracks the least distance between two bodies inside the integrator's steps (off by default).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from apogen.harness.check.reference import lvlh
from apogen.harness.sim.actuators import ReactionWheels, ThrusterBank, ThrusterConfig
from apogen.harness.sim.attitude import quat_to_dcm
from apogen.harness.sim.environment import Body, PlantConfig, initial_state, rigid_body_rhs
from apogen.harness.sim.relative import relative_lvlh_diff
from apogen.harness.sim.scenarios import KM, Scenario


K_EIG, C_EIG = 9.54, 5.5  # eigenaxis gains, section 8.2
#: points per integrator step at which ``Plant.watch_distances`` samples a distance
WATCH_SUB = 8


class Plant:
    """Target, chaser (thrusters + wheels, eigenaxis hold) and optional obstacle, integrated by
    solve_ivp between commands. ``t``, ``y`` the current time and state."""

    def __init__(self, sc: Scenario, ideal: bool = False, cfg: PlantConfig | None = None):
        self.sc = sc
        self.cfg = cfg or PlantConfig()
        self.body = Body(mass=sc.mass, side=sc.side, inertia=sc.inertia)
        self.m = float(sc.mass)
        self.bank = ThrusterBank(ThrusterConfig(mass=sc.mass), ideal=ideal)
        self.wheels = ReactionWheels(ideal=ideal)
        # the same wheels without the built-in gyroscopic feed-forward (added in _wheels)
        self._wheels_ff = ReactionWheels(replace(self.wheels.config, gyro_feedforward=False), ideal=ideal)
        self._Ifw = float(self.wheels.config.inertia)
        self._J = tuple(tuple(float(x) for x in row) for row in self.body.J)
        self._q_ref = tuple(float(x) for x in np.asarray(sc.q_chaser, float) / np.linalg.norm(sc.q_chaser))
        self.ideal = ideal
        self.J = self.body.J
        self.C_ref = quat_to_dcm(sc.q_chaser)
        yt = initial_state(np.array(sc.target_r) * KM, np.array(sc.target_v) * KM, sc.q_target)
        parts = [yt]
        self.i_c = 13
        parts += [np.array(sc.chaser_r) * KM - yt[0:3], np.array(sc.chaser_v) * KM - yt[3:6],
                  np.asarray(sc.q_chaser, float), np.zeros(3)]
        self.has_obs = sc.obstacle_r is not None
        n = 26
        if self.has_obs:
            self.i_o = n
            parts += [np.array(sc.obstacle_r) * KM - yt[0:3], np.array(sc.obstacle_v) * KM - yt[3:6],
                      np.asarray(sc.q_obstacle, float), np.zeros(3)]
            n += 13
        self.i_f, self.i_w, self.i_e = n, n + 6, n + 9
        parts += [np.zeros(6), np.zeros(3), np.zeros(1)]
        self.y = np.concatenate(parts)
        self.t = 0.0
        self.nfev = 0
        self.atol = self._atol() * sc.atol_scale
        self._bodies = [(self.i_c, True)] + ([(self.i_o, False)] if self.has_obs else [])
        #: None: the eigenaxis hold of q_chaser(t0); else (t, q, w) -> commanded body torque (N m)
        self.attitude_law = None
        self._watch = ()

    def _atol(self):
        a = [1e-4] * 3 + [1e-7] * 3 + [1e-11] * 4 + [1e-12] * 3
        rel = [1e-7] * 3 + [1e-10] * 3 + [1e-11] * 4 + [1e-12] * 3
        a += rel * (2 if self.has_obs else 1)
        a += [1e-7] * 6 + [1e-8] * 3 + [1e-10]
        return np.array(a)

    # -- state access ------------------------------------------------------------------------
    def abs_state(self, i, y=None):
        y = self.y if y is None else y
        out = y[i:i + 13].copy()
        out[0:6] += y[0:6]
        return out

    def rel(self, i=None, y=None):
        y = self.y if y is None else y
        i = self.i_c if i is None else i
        return relative_lvlh_diff(y[0:13], y[i:i + 3], y[i + 3:i + 6])

    def obstacle_rel(self, y=None):
        return self.rel(self.i_o, y) if self.has_obs else (None, None)

    # -- distances between the commands --------------------------------------------------------
    def watch_distances(self, pairs):
        """Track the least distance (m) of each pair of bodies over the integration from now on,
        inside every integrator step as well as at its ends. ``pairs``: (i, j), the state offsets
        of two bodies' ECI differences from the target (``i_c``, ``i_o``), j None for the target
        itself. The LVLH frame is a rotation of ECI about the target, so |dr_i - dr_j| is the
        distance of the LVLH relative positions. ``min_distance`` (m) and ``min_distance_t`` (s)
        hold the least distance of each pair so far and when it was reached. The reference plant
        reads solve_ivp's dense output (DOP853: the 7th-order interpolant of each step, three more
        derivative evaluations per step; the steps and states are unchanged) at ``WATCH_SUB``
        points per step; where d . d' turns from negative to non-negative between two of them (a
        minimum inside) it finds the root of d . d' (brentq)."""
        self._watch = tuple((int(i), None if j is None else int(j)) for i, j in pairs)
        self.min_distance = np.array([np.linalg.norm(_sep(self.y, i, j)[0]) for i, j in self._watch])
        self.min_distance_t = np.full(len(self._watch), self.t)

    def _watch_segment(self, sol):
        """Update ``min_distance`` over one solve_ivp solution with dense output."""
        ts = sol.t
        if ts.size < 2:
            return
        T = np.append((ts[:-1, None] + np.diff(ts)[:, None] * (np.arange(WATCH_SUB) / WATCH_SUB)).ravel(), ts[-1])
        Y = sol.sol(T)
        for k, (i, j) in enumerate(self._watch):
            d, v = _sep(Y, i, j)
            g, q, speed = np.sqrt((d * d).sum(0)), (d * v).sum(0), np.sqrt((v * v).sum(0))
            m = int(np.argmin(g))
            best, tbest = self.min_distance[k], self.min_distance_t[k]
            if g[m] < best:
                best, tbest = g[m], T[m]

            def dq(t):
                dd, vv = _sep(sol.sol(t), i, j)
                return float(dd @ vv)

            for b in np.nonzero((q[:-1] < 0.0) & (q[1:] >= 0.0))[0]:
                # |d| falls by at most (T[b+1] - T[b]) max |d'| inside: skip a bracket that cannot beat best
                if min(g[b], g[b + 1]) - 2.0 * (T[b + 1] - T[b]) * max(speed[b], speed[b + 1]) >= best:
                    continue
                tr = brentq(dq, T[b], T[b + 1], xtol=1e-12)
                gr = float(np.linalg.norm(_sep(sol.sol(tr), i, j)[0]))
                if gr < best:
                    best, tbest = gr, tr
            self.min_distance[k], self.min_distance_t[k] = best, tbest

    # -- dynamics ----------------------------------------------------------------------------
    def attitude_torque(self, q, w, q_ref=None):
        """Eigenaxis command -k J eps_e - c J w + w x J w (body, N m); floats, no numpy.
        ``q_ref`` (unit, scalar last; default the fixed q_chaser(t0)) is the reference."""
        e1, e2, e3, et = (float(x) for x in q)
        r1, r2, r3, rt = self._q_ref if q_ref is None else q_ref
        # q_e = q (x) q_ref^-1 (C_e = C(q) C(q_ref)^T), eta_e >= 0
        a1 = rt * e1 - et * r1 + (e2 * r3 - e3 * r2)
        a2 = rt * e2 - et * r2 + (e3 * r1 - e1 * r3)
        a3 = rt * e3 - et * r3 + (e1 * r2 - e2 * r1)
        if et * rt + e1 * r1 + e2 * r2 + e3 * r3 < 0.0:
            a1, a2, a3 = -a1, -a2, -a3
        wx, wy, wz = (float(x) for x in w)
        (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = self._J
        hx, hy, hz = j00 * wx + j01 * wy + j02 * wz, j10 * wx + j11 * wy + j12 * wz, j20 * wx + j21 * wy + j22 * wz
        ux = -K_EIG * a1 - C_EIG * wx
        uy = -K_EIG * a2 - C_EIG * wy
        uz = -K_EIG * a3 - C_EIG * wz
        return np.array([j00 * ux + j01 * uy + j02 * uz + (wy * hz - wz * hy),
                         j10 * ux + j11 * uy + j12 * uz + (wz * hx - wx * hz),
                         j20 * ux + j21 * uy + j22 * uz + (wx * hy - wy * hx)])

    def _wheels(self, Om, tau_c, w):
        """(dOmega/dt, torque on the body). Modelled wheels: ReactionWheels.derivative with the
        gyroscopic feed-forward -w x h added to the command here (same motor torque as
        gyro_feedforward=True, one cross product in floats instead of numpy's), body torque
        -I dOmega/dt - w x h as ReactionWheels.body_torque. Ideal: exactly tau_c."""
        I = self._Ifw
        wx, wy, wz = (float(x) for x in w)
        hx, hy, hz = (I * float(x) for x in Om)
        g = np.array([wy * hz - wz * hy, wz * hx - wx * hz, wx * hy - wy * hx])  # w x h
        if self.ideal:
            return (-tau_c - g) / I, tau_c
        dOm = self._wheels_ff.derivative(Om, tau_c + g)
        return dOm, -I * dOm - g

    def rhs(self, t, y):
        self.nfev += 1
        cfg, body = self.cfg, self.body
        out = np.empty_like(y)
        yt = y[0:13]
        dt_ = rigid_body_rhs(t, yt, cfg, body)
        out[0:13] = dt_
        # chaser
        ic = self.i_c
        yc = y[ic:ic + 13].copy()
        yc[0:6] += yt[0:6]
        f_act = y[self.i_f:self.i_f + 6]
        Om = y[self.i_w:self.i_w + 3]
        wc = yc[10:13]
        F_body = self.bank.force(f_act, t)
        if self.attitude_law is None:
            tau_c = self.attitude_torque(yc[6:10], wc)
        else:
            tau_c = self.attitude_law(t, yc[6:10], wc)
        dOm, tau_b = self._wheels(Om, tau_c, wc)
        dc = rigid_body_rhs(t, yc, cfg, body, f_ctrl_body=F_body, tau_ctrl=tau_b)
        out[ic:ic + 6] = dc[0:6] - dt_[0:6]
        out[ic + 6:ic + 13] = dc[6:13]
        if self.has_obs:
            io = self.i_o
            yo = y[io:io + 13].copy()
            yo[0:6] += yt[0:6]
            do = rigid_body_rhs(t, yo, cfg, body)
            out[io:io + 6] = do[0:6] - dt_[0:6]
            out[io + 6:io + 13] = do[6:13]
        out[self.i_f:self.i_f + 6] = self.bank.derivative(t, f_act)
        out[self.i_w:self.i_w + 3] = dOm
        out[self.i_e] = float(np.abs(F_body).sum()) / self.m
        return out

    def command_force_lvlh(self, F_lvlh):
        """Issue a thrust command (N, LVLH) at the current time. Returns the body command."""
        C_l, _ = lvlh(self.y[0:3], self.y[3:6])
        qc = self.y[self.i_c + 6:self.i_c + 10]
        F_body = quat_to_dcm(qc) @ (C_l.T @ np.asarray(F_lvlh, float))
        self.bank.command(self.t, F_body)
        return F_body

    def command_force_eci(self, F_eci):
        """Issue a thrust command (N, ECI) at the current time, rotated into the body axes with
        the chaser's attitude now (the jets then hold it in body axes). Returns the body command."""
        qc = self.y[self.i_c + 6:self.i_c + 10]
        F_body = quat_to_dcm(qc) @ np.asarray(F_eci, float)
        self.bank.command(self.t, F_body)
        return F_body

    def advance(self, t1, method="DOP853"):
        """Integrate to t1, restarting at every thruster switch and wheel speed-limit event."""
        t1 = float(t1)
        while self.t < t1 - 1e-12:
            ts = min(self.bank.next_switch_time(self.t), t1)
            events = self.wheels.speed_events(self.i_w, self.y[self.i_w:self.i_w + 3]) if not self.ideal else None
            sol = solve_ivp(self.rhs, (self.t, ts), self.y, method=method, rtol=self.sc.rtol,
                            atol=self.atol, events=events or None, dense_output=bool(self._watch))
            if sol.status < 0:
                raise RuntimeError(f"integration failed at t = {self.t:g} s: {sol.message}")
            if self._watch:
                self._watch_segment(sol)
            self.y = sol.y[:, -1].copy()
            self.t = float(sol.t[-1])
            if sol.status == 1:  # a wheel reached its speed limit
                self.y[self.i_w:self.i_w + 3] = self.wheels.clip_speed(self.y[self.i_w:self.i_w + 3])
            else:
                self.t = ts
            q = self.y[self.i_c + 6:self.i_c + 10]
            self.y[self.i_c + 6:self.i_c + 10] = q / np.linalg.norm(q)


def _sep(Y, i, j):
    """(position, velocity) of the body at offset i of the state (or states, one per column) Y
    relative to the body at j (None: the target; the offsets hold ECI differences from it)."""
    d, v = Y[i:i + 3], Y[i + 3:i + 6]
    if j is None:
        return d, v
    return d - Y[j:j + 3], v - Y[j + 3:j + 6]
