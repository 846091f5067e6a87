"""Dispersions of a plant campaign (``[campaign.NAME]``, ``apogen.config.CampaignConfig``): one
sample's draws, and the actuator hooks the plant lacks, added here by subclassing.

Draws: sample i of seed s uses ``apogen.harness.campaign.runner.sample_seed(s, i)``, spawned into
two independent streams: the first draws the dispersions (``draw``), the second the navigation
noise along the run (``noise_rng``). A sample therefore depends only on (s, i), not on the
number of samples, their order or the worker that flies it. The draw order within a sample is
fixed (initial state, mass, inertia, jets, wheels, navigation biases), and every quantity is
drawn even when its spread is 0, so that changing one spread leaves the others' draws alone.

Physical draws. A spread that would make its quantity non-physical with any useful probability is
refused before the first sample: the relative spreads (inertia, jet scale, wheel friction) at
most ``apogen.config.SPREAD_MAX`` (checked with the configuration), the mass spread at most
``SPREAD_MAX`` of the nominal mass (``check_spreads``, at the campaign's start). The floors (a
mass of 0.1 of the nominal, e = -0.9, a jet or friction factor of 0) then lie 4.5 to 5 standard
deviations away (probability below 4e-6 per value); a value still drawn past one is clipped to
it, and the sample records how many were (``clipped``). The inertia is dispersed as a body: the
nominal mass distribution stretched along the body axes (``dispersed_inertia``), so every draw
is a rigid body's inertia and none is refused or redrawn.

Actuator hooks (the plant files are not edited):

* ``DispersedThrusterBank`` (a ``ThrusterBank``): the body force is ``L1' diag(scale) f_act`` with
  ``L1'`` the configuration matrix whose columns are tilted by the misalignment rotations and
  ``scale`` the per-jet scale factors, 0 for the failed jet. The allocation still assumes the
  nominal ``L1`` (the guidance and the allocator do not know the errors).
* Wheel friction: ``friction_wheels`` gives the ``ReactionWheels`` pair the plant uses (its
  friction coefficients scaled per wheel). ``apogen.harness.campaign.plant_campaign.fly`` puts
  both into the plant it builds (instance attributes; the plant's code is unchanged).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from apogen.config import SPREAD_MAX, CampaignConfig, ConfigError, inertia_problem
from apogen.harness.campaign.runner import cwh_from_rng, sample_seed
from apogen.harness.sim.actuators import L1, ReactionWheels, ThrusterBank, WheelConfig


def _rot(phi) -> np.ndarray:
    """Rotation matrix of the rotation vector phi (Rodrigues)."""
    phi = np.asarray(phi, float)
    a = float(np.linalg.norm(phi))
    if a < 1e-300:
        return np.eye(3)
    k = phi / a
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K


@dataclass(frozen=True)
class Draw:
    """One sample's dispersions (plain lists and floats: picklable, JSON-able)."""

    i: int
    dr0: tuple  # LVLH relative position, m (nominal: offset from the scenario's; section_8_1: the state)
    dv0: tuple  # LVLH relative velocity, m/s (same reading)
    mass: float  # kg
    inertia_scale: tuple  # e (the body stretched by sqrt(1 + e) along each axis: dispersed_inertia)
    jet_tilt: tuple  # 6 x 3 rotation vectors, rad
    jet_scale: tuple  # 6 factors (0 for the failed jet)
    failed_jet: int  # 0 none, 1..6
    friction_scale: tuple  # 3 factors (one per wheel)
    nav_pos_bias: tuple  # m
    nav_vel_bias: tuple  # m/s
    nav_att_bias: tuple  # rad (rotation vector)
    clipped: int = 0  # how many drawn values were clipped to their floor (mass, e, jet and friction factors)

    def inputs(self) -> dict:
        """The flat inputs a results row records."""
        out = {"dr0_x": self.dr0[0], "dr0_y": self.dr0[1], "dr0_z": self.dr0[2],
               "dv0_x": self.dv0[0], "dv0_y": self.dv0[1], "dv0_z": self.dv0[2], "mass": self.mass}
        out.update({f"inertia_e{k}": self.inertia_scale[k] for k in range(3)})
        out["jet_tilt_max"] = float(max(np.linalg.norm(np.asarray(self.jet_tilt), axis=1)))
        out.update({f"jet_scale{k + 1}": self.jet_scale[k] for k in range(6)})
        out["failed_jet"] = self.failed_jet
        out.update({f"friction_scale{k}": self.friction_scale[k] for k in range(3)})
        out.update({f"nav_pos_bias_{a}": self.nav_pos_bias[k] for k, a in enumerate("xyz")})
        out.update({f"nav_vel_bias_{a}": self.nav_vel_bias[k] for k, a in enumerate("xyz")})
        out.update({f"nav_att_bias_{a}": self.nav_att_bias[k] for k, a in enumerate("xyz")})
        out["clipped"] = self.clipped
        return out


INPUT_COLUMNS = tuple(Draw(0, (0,) * 3, (0,) * 3, 0.0, (0,) * 3, ((0,) * 3,) * 6, (1,) * 6, 0, (1,) * 3,
                           (0,) * 3, (0,) * 3, (0,) * 3).inputs())


def streams(seed: int, i: int) -> tuple[np.random.Generator, np.random.Generator]:
    """(dispersion draws, navigation noise) generators of sample i of seed."""
    a, b = sample_seed(seed, i).spawn(2)
    return np.random.default_rng(a), np.random.default_rng(b)


#: the floors a drawn value is clipped to: mass (fraction of the nominal), e of the inertia, the
#: jet and wheel-friction factors
MASS_FLOOR = 0.1
E_FLOOR = -0.9
FACTOR_FLOOR = 0.0


def check_spreads(cc: CampaignConfig, nominal_mass: float) -> None:
    """Refuse (ConfigError) a mass spread above ``SPREAD_MAX`` of the nominal mass: the mass would
    reach its floor with useful probability. (The relative spreads are checked with the
    configuration, ``apogen.config``.)"""
    hi = SPREAD_MAX * float(nominal_mass)
    if cc.mass_std > hi:
        raise ConfigError(f"mass_std: must be in [0, {hi:g}] kg (at most {SPREAD_MAX:g} of the nominal mass, "
                          f"{float(nominal_mass):g} kg), got {cc.mass_std:g}")


def draw(cc: CampaignConfig, seed: int, i: int, nominal_mass: float = 100.0) -> Draw:
    """Sample i's dispersions under ``cc`` (whose spreads were checked before the campaign: the
    configuration's ranges and ``check_spreads``)."""
    rng, _ = streams(seed, i)
    if cc.initial == "section_8_1":
        r0, v0 = cwh_from_rng(rng)
    else:
        r0 = rng.normal(0.0, 1.0, 3) * np.asarray(cc.r0_std)
        v0 = rng.normal(0.0, 1.0, 3) * np.asarray(cc.v0_std)
    clipped = 0

    def floor(x, lo):
        nonlocal clipped
        x = np.asarray(x, float)
        clipped += int(np.count_nonzero(x < lo))
        return np.maximum(x, lo)

    mass = floor(nominal_mass + cc.mass_std * rng.normal(), MASS_FLOOR * nominal_mass)
    e = floor(cc.inertia_std * rng.normal(0.0, 1.0, 3), E_FLOOR)
    tilt = cc.thruster_misalignment_std * rng.normal(0.0, 1.0, (6, 3))
    scale = floor(1.0 + cc.thruster_scale_std * rng.normal(0.0, 1.0, 6), FACTOR_FLOOR)
    pick = int(rng.integers(1, 7))
    failed = pick if cc.failed_jet == "random" else int(cc.failed_jet)
    if failed:
        scale[failed - 1] = 0.0
    fr = floor(1.0 + cc.wheel_friction_std * rng.normal(0.0, 1.0, 3), FACTOR_FLOOR)
    pb = rng.normal(0.0, 1.0, 3) * np.asarray(cc.nav_pos_bias_std)
    vb = rng.normal(0.0, 1.0, 3) * np.asarray(cc.nav_vel_bias_std)
    ab = rng.normal(0.0, 1.0, 3) * np.asarray(cc.nav_att_bias_std)
    tup = lambda a: tuple(float(x) for x in np.ravel(a))  # noqa: E731
    return Draw(int(i), tup(r0), tup(v0), float(mass), tup(e), tuple(tup(t) for t in tilt), tup(scale),
                failed, tup(fr), tup(pb), tup(vb), tup(ab), clipped)


def dispersed_inertia(J0, e) -> tuple:
    """The inertia of the nominal body stretched by sqrt(1 + e_i) along body axis i.

    A rigid body's inertia is J = tr(M) I - M with M its second moment of mass (positive
    semidefinite); the stretch x -> S x, S = diag(sqrt(1 + e)), makes it S M S. So
    M0 = tr(J0)/2 I - J0, M = S M0 S, J = tr(M) I - M: for e > -1 every draw is a rigid body's inertia
    (each principal moment at most the sum of the other two), and ``e`` scales the second moments
    (the products of inertia by sqrt((1 + e_i)(1 + e_j))). ``J0`` must be a rigid body's
    (ValueError otherwise)."""
    why = inertia_problem(J0)
    if why:
        raise ValueError(f"nominal inertia: {why}")
    J0 = np.asarray(J0, float)
    M0 = 0.5 * np.trace(J0) * np.eye(3) - J0
    S = np.diag(np.sqrt(1.0 + np.asarray(e, float)))
    M = S @ M0 @ S
    J = np.trace(M) * np.eye(3) - M
    return tuple(tuple(float(x) for x in row) for row in 0.5 * (J + J.T))


def jet_matrix(d: Draw) -> np.ndarray:
    """The true configuration matrix: column j is jet j's nominal direction tilted by its rotation,
    times its scale factor (0: failed off)."""
    M = np.empty((3, 6))
    for j in range(6):
        M[:, j] = d.jet_scale[j] * (_rot(d.jet_tilt[j]) @ L1[:, j])
    return M


class DispersedThrusterBank(ThrusterBank):
    """A ``ThrusterBank`` whose jets push along ``matrix`` (3 x 6, ``jet_matrix``) instead of L1.
    Allocation, shaping, delay and lag are the parent's (built on the nominal L1). Ideal mode: the
    commanded body force through the same errors, ``matrix @ allocate(F)`` (no limits or lag)."""

    def __init__(self, config, matrix, ideal: bool = False):
        super().__init__(config, ideal=ideal)
        self.matrix = np.asarray(matrix, float).reshape(3, 6)

    def force(self, f_act, t: float | None = None) -> np.ndarray:
        if self.ideal:
            from apogen.harness.sim.actuators import allocate

            return self.matrix @ allocate(super().force(f_act, t))
        return self.matrix @ np.asarray(f_act, dtype=float).reshape(6)


def friction_wheels(base: WheelConfig, scale, ideal: bool) -> tuple[ReactionWheels, ReactionWheels]:
    """(wheels, the same without the gyroscopic feed-forward) with friction scaled per wheel.

    ``ReactionWheels`` takes one Coulomb and one viscous coefficient for the three wheels, so the
    per-wheel factors are realised by a subclass whose friction multiplies elementwise."""
    s = np.asarray(scale, float).reshape(3)

    class _Wheels(ReactionWheels):
        friction_scale = tuple(float(x) for x in s)  # read by the fast plant

        def friction(self, Omega):
            return s * super().friction(Omega)

    return _Wheels(base, ideal=ideal), _Wheels(replace(base, gyro_feedforward=False), ideal=ideal)


def supports_actuator_dispersions(plant) -> bool:
    """Whether a plant has the reference plant's actuator attributes (``bank``, ``wheels``,
    ``_wheels_ff``) that the campaign replaces by the dispersed ones."""
    return all(hasattr(plant, a) for a in ("bank", "wheels", "_wheels_ff"))
