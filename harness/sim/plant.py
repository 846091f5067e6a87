"""Closed-loop runs of the chapter 8.2 scenarios in the high-fidelity plant (issue 5, items 3, 4, 6).

Three rigid bodies (``apogen.harness.sim.environment``): target, chaser and optionally an obstacle
spacecraft, all under the configured environment (default: every model on). The chaser carries
the six thrusters and the three reaction wheels of ``apogen.harness.sim.actuators``; the guidance is the
generated C (``apogen.harness.build.laws``: APF, AAPF; ``lq_final_approach_gain`` for Table 8-10)
called through cffi at a fixed control period.

Choices (the dissertation leaves them open; each scenario repeats the relevant ones in ``notes``)
---------------------------------------------------------------------------------------------
* **Navigation = truth**: the guidance sees the exact relative state of the plant at each
  control instant (no sensor model, no filter).
* **Relative state**: chaser minus target in the target's LVLH frame (``apogen.harness.check.reference.lvlh``:
  x radial, y along-track, z orbit normal), velocity as seen in the rotating frame,
  ``v_rel = C (v_c - v_t) - w x r_rel`` with ``w = [0, 0, |h|/|r|^2]`` from the target's
  osculating state (the frame's small out-of-plane rotation under J2 etc. is neglected).
* **State layout**: the target's 13-state is absolute (ECI); the chaser's and the obstacle's
  translational states are carried as differences from the target in ECI (Encke-like), so
  the integrator's error control acts on the relative motion (m, not 7000 km). Attitude and
  rates are absolute. Then the thruster lag states f_act (6, N), the wheel speeds (3, rad/s)
  and the accumulated delta-v (1, m/s).
* **Force tracking of APF/AAPF impulses**: the commanded dv (LVLH) is realised over the next
  control period by the constant force ``F = m dv / dt``, rotated LVLH -> ECI -> chaser body
  at the control instant and sent through ``ThrusterBank.command`` (allocation, fix-up,
  saturation, deadband, 1 ms delay, lag 100/(s+100)).
* **LQ final approach**: ``F = -m K(tau) x`` every control period, x = [r; v] in LVLH, with the
  time to go held at tau = tf = 50 s (receding horizon, ``lq_horizon="receding"``, default).
  Figure 8-19 runs 100 s and stays within 0.2 m; the shrinking horizon tau = max(tf - t, 0)
  (``lq_horizon="shrinking"``) decays to K(0) = R^-1 [0 I] S_f, which acts on the velocity only,
  and the chaser drifts off (measured: 0.6 m at 20 s, 3.4 m at 100 s).
* **Attitude**: the chaser holds its initial attitude inertially fixed (q_ref = q_c(t0) of
  Table 8-4) with the eigenaxis law ``tau = -k J eps_e - c J w + w x J w`` (k = 9.54, c = 5.5,
  section 8.2), ``q_e`` the rotation from the reference to the body (C_e = C(q) C(q_ref)^T,
  sign chosen so eta_e >= 0). The law is evaluated continuously (inside the derivative), as an
  analog attitude loop: with k = 9.54 s^-2 a 1 s zero-order hold would be unstable. The torque
  goes through ``ReactionWheels`` (gyroscopic feed-forward, friction, limits). Target and
  obstacle are uncontrolled rigid bodies.
* **Obstacle**: the obstacle spacecraft's relative position and rate (LVLH) are passed in the
  first obstacle slot of the generated CWH laws at every step; the 13 unused slots sit at
  1e7 m with zero rate.
* **AAPF hand-over**: on ``APO_HANDOVER`` the run continues with the generated APF step and
  P = R'R / k (k of the generation), the AAPF law with frozen estimates (as apogen.harness.sim.closed_loop).
* **Effort**: the integral of ||F_body||_1 / m dt (m/s), i.e. the sum of the six jet forces
  (one-directional, so this is the 1-norm in the thruster axes); carried as an ODE state, so
  it is the delivered (lagged, saturated, dead-banded) thrust, not the command.
* **Integrator**: scipy ``solve_ivp`` DOP853, rtol = 1e-10 and per-component atol (relative
  position 1e-7 m, relative velocity 1e-10 m/s, target position 1e-4 m, target velocity
  1e-7 m/s, quaternions 1e-11, rates 1e-12 rad/s, lag states 1e-7 N, wheel speeds 1e-8 rad/s,
  delta-v 1e-10 m/s). Each control period is split at ``ThrusterBank.next_switch_time`` (the
  command + 1 ms), so no switch is inside a step; wheel speed limits are terminal events.
  The lag pole (100 s^-1) bounds DOP853's step to a few hundredths of a second; see
  ``apogen bench --suite plant`` (``apogen.harness.bench.plant``) for the measured cost
  and the LSODA/Radau comparison.

The CWH laws' k, psi, sigma, N and impulse bound are generation-time parameters (the committed
generated/ has Tables 5-1/8-1's: k = 0.002, psi = 1.5e5, sigma = 1e4 m^2, ||dv|| <= 1 m/s). The
chapter 8.2 runs need the bound of the Table 8-4 thrusters over one period (``BOUND_82``) and the
obstacle runs Tables 8-8/8-9's potential (psi = 2.5e6, sigma = 2.5e3 m^2, k = 0.004 APF / 0.001
AAPF): ``guidance_dir`` generates the guid_cwh family with those values once into the user's
cache (``apogen.cached_generation``; a few seconds each, three in all) and the run loads it;
``Scenario.gen_dir`` points at an existing one instead.

Modules
-------
``scenarios`` (``Scenario``, ``SCENARIOS``, ``guidance_dir``), ``relative`` (LVLH relative states),
``attitude`` (quaternions, attitude error), ``plant_model`` (``Plant``: state layout, derivative,
integration), ``runner`` (``run``), ``result`` (``SimResult``), ``figures`` (its PNGs) and
``simulate`` (``apogen simulate``: ``table``, ``main``); this module re-exports their public names.
"""
from __future__ import annotations

from apogen.harness.sim.actuators import ThrusterConfig
from apogen.harness.sim.attitude import attitude_error, dcm_to_quat
from apogen.harness.sim.plant_model import C_EIG, K_EIG, Plant
from apogen.harness.sim.relative import lvlh_to_eci, lvlh_to_eci_diff, relative_lvlh, relative_lvlh_diff
from apogen.harness.sim.result import SimResult, maneuvers
from apogen.harness.sim.runner import FAR, HANDOVER, OK, mean_motion, run
from apogen.harness.sim.scenarios import (BOUND_82, KM, SCENARIOS, Scenario, coast_scenario, guidance_dir,
                                          relative_scenario, with_period)
from apogen.harness.sim.simulate import main, table

__all__ = [
    "ThrusterConfig", "attitude_error", "dcm_to_quat", "C_EIG", "K_EIG", "Plant",
    "lvlh_to_eci", "lvlh_to_eci_diff", "relative_lvlh", "relative_lvlh_diff", "SimResult", "maneuvers",
    "FAR", "HANDOVER", "OK", "mean_motion", "run", "BOUND_82", "KM", "SCENARIOS", "Scenario", "coast_scenario",
    "guidance_dir", "relative_scenario", "with_period", "main", "table",
]
