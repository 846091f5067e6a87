"""The closed loop in the plant: ``run`` flies one scenario (``apogen.harness.sim.scenarios``) in
the ``Plant``, calling the generated guidance (APF, AAPF through ``apogen.harness.build.laws``, or
the LQ final-approach gain) at every control instant with the exact relative state, realising its
command as a thrust held over the period (hand-over from AAPF to APF included), and records the
histories into a ``SimResult``.
"""
from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from apogen.harness.sim.attitude import attitude_error
from apogen.harness.sim.environment import PlantConfig
from apogen.harness.sim.plant_model import Plant
from apogen.harness.sim.result import SimResult
from apogen.harness.sim.scenarios import SCENARIOS, Scenario, flown, guidance_dir, periods


OK, HANDOVER = 0, 6
FAR = 1.0e7  # m, where unused obstacle slots sit


def mean_motion(r, v, mu) -> float:
    """sqrt(mu / a^3) of the osculating orbit (vis-viva)."""
    r, v = np.asarray(r, float), np.asarray(v, float)
    a = 1.0 / (2.0 / np.linalg.norm(r) - (v @ v) / mu)
    return math.sqrt(mu / a**3)


class Guidance:
    """The guidance a scenario flies, initialised on the plant's state. APF/AAPF: the generated
    CWH law (the AAPF with n from the target's osculating orbit, handed over on ``APO_HANDOVER`` to
    the APF with P = R'R / k, the AAPF law with frozen estimates; a ``margin`` scenario flies the
    firing-margin variants, ``apo_cwh_apf_margin_step`` and ``apo_cwh_aapf_margin_step``, handing
    over to the APF's); lq: ``lq_final_approach_gain``, u = -K(tau) x; planner: ``apo_cwh_plan``
    (``apogen.harness.sim.planner_guidance``); coast: none. ``command`` is one control instant;
    ``statuses`` counts the statuses returned, ``handover_time`` is when the AAPF handed over (or
    None)."""

    def __init__(self, sc: Scenario, plant):
        from apogen.harness.build.laws import library, make_law

        self.sc = sc
        self.law, self.n_obs, self.k_gen, self.gain, self.planner = None, 0, None, None, None
        self.variant = "_margin" if sc.margin else ""
        if sc.kind in ("apf", "aapf"):
            self.law = make_law("cwh", sc.kind + self.variant, gen_dir=sc.gen_dir)
            self.n_obs = self.law.n_obstacles
            if sc.kind == "aapf":
                n = mean_motion(plant.y[0:3], plant.y[3:6], plant.cfg.mu)
                st = self.law.init(n=n, T=sc.T, theta0=np.asarray(sc.theta0, float))
            else:
                st = self.law.init()
            if st != OK:
                raise RuntimeError(f"{sc.name}: guidance init returned {st}")
            self.k_gen = float(self.law._step.entry["generation_parameters"]["k"])
        elif sc.kind == "lq":
            lib = library(sc.gen_dir) if sc.gen_dir else library()
            self.gain = lib.functions["lq_final_approach_gain"]
        elif sc.kind == "planner":
            from apogen.harness.sim.actuators import ThrusterConfig
            from apogen.harness.sim.planner_guidance import PlannerLaw, planner_bounds

            lib = library(sc.gen_dir) if sc.gen_dir else library()
            n = mean_motion(plant.y[0:3], plant.y[3:6], plant.cfg.mu)
            ko = sc.obstacle_r is not None and sc.plan_keepout is not None
            self.planner = PlannerLaw(lib.functions["cwh_plan_keepout" if ko else "cwh_plan"], n, sc.arrival, sc.rf,
                                      *planner_bounds(ThrusterConfig().f_max), margin=sc.thrust_margin,
                                      keepout_radius=sc.plan_keepout if ko else None)
        elif sc.kind != "coast":
            raise ValueError(f"unknown scenario kind {sc.kind!r}")
        self.P = np.asarray(sc.P, float)
        self.rf, self.vf = np.asarray(sc.rf, float), np.zeros(3)
        self.statuses: dict[int, int] = {}
        self.handover_time = None

    @property
    def active(self) -> bool:
        """Whether the guidance commands anything (coast: no)."""
        return self.law is not None or self.gain is not None or self.planner is not None

    def command(self, tk, dt, r, v, obs, obs_v, m):
        """(force in N, LVLH, to hold over the period; the status) from the relative state r, v the
        guidance sees at tk, the obstacle slots obs, obs_v and the mass m it assumes. Any status
        other than OK (HANDOVER for the AAPF, once) raises RuntimeError."""
        from apogen.harness.build.laws import make_law
        from apogen.harness.sim.closed_loop import theta_to_R

        sc = self.sc
        if self.law is not None:
            status, dv, _ = self.law.step(dt, r, v, self.rf, self.vf, obs, obs_v, self.P)
            if status == HANDOVER and sc.kind == "aapf" and self.handover_time is None:
                self.statuses[status] = self.statuses.get(status, 0) + 1
                Rm = theta_to_R(self.law.state["theta"])
                self.P = Rm.T @ Rm / self.k_gen
                self.law = make_law("cwh", "apf" + self.variant, gen_dir=sc.gen_dir)
                self.law.init()
                self.handover_time = float(tk)
                status, dv, _ = self.law.step(dt, r, v, self.rf, self.vf, obs, obs_v, self.P)
            self.statuses[status] = self.statuses.get(status, 0) + 1
            if status != OK:
                raise RuntimeError(f"{sc.name}: guidance returned status {status} at t = {tk:g} s")
            return m * dv / dt, status
        if self.planner is not None:
            x_obs = None if self.planner.keepout is None else np.concatenate([obs[0], obs_v[0]])
            f, status = self.planner.command(tk, dt, r, v, x_obs)
            self.statuses[status] = self.statuses.get(status, 0) + 1
            return m * f, status
        if self.gain is not None:
            tau = sc.tf if sc.lq_horizon == "receding" else max(sc.tf - tk, 0.0)
            status, S, K = self.gain(tau)
            self.statuses[status] = self.statuses.get(status, 0) + 1
            if status != OK:
                raise RuntimeError(f"{sc.name}: lq gain returned status {status} at t = {tk:g} s")
            return -m * (K @ np.concatenate([r, v])), status
        return np.zeros(3), OK


def run(scenario: Scenario | str, progress=True, *, ideal: bool = False, t_end: float | None = None,
        cfg: PlantConfig | None = None, method: str = "DOP853", on_step=None,
        plant: str = "reference") -> SimResult:
    """Fly one scenario. ``progress``: True, False or an ``apogen.progress.Progress``.
    ``on_step(k, t, plant, status)`` is called after every guidance step (tests). Any guidance
    status other than OK (or HANDOVER for the AAPF) raises RuntimeError. ``plant``: "reference"
    (``Plant``, Python) or "fast" (``FastPlant``, the same physics in C), or a callable
    ``(scenario, ideal=, cfg=) -> plant``. A period longer than the run, or more than
    ``scenarios.MAX_PERIODS`` periods, raises ValueError before anything is flown."""
    from apogen.progress import Progress

    if not (plant in ("reference", "fast") or callable(plant)):
        raise ValueError(f"plant must be 'reference' or 'fast', got {plant!r}")
    sc = SCENARIOS[scenario] if isinstance(scenario, str) else scenario
    t_end = float(sc.t_end if t_end is None else t_end)
    dt = float(sc.dt)
    Kn = periods(dt, t_end) + 1
    pr = progress if isinstance(progress, Progress) else Progress(quiet=not progress)
    gd = guidance_dir(sc, progress=pr)
    if gd != sc.gen_dir:
        sc = replace(sc, gen_dir=gd)
    plant_name = plant if isinstance(plant, str) else getattr(plant, "__name__", type(plant).__name__)
    if plant == "reference":
        plant = Plant(sc, ideal=ideal, cfg=cfg)
    elif plant == "fast":
        from apogen.harness.sim.fast_plant import FastPlant

        plant = FastPlant(sc, ideal=ideal, cfg=cfg)
    else:
        plant = plant(sc, ideal=ideal, cfg=cfg)
    m = plant.m
    g = Guidance(sc, plant)
    obs = np.full((max(g.n_obs, 1), 3), FAR)
    obs_v = np.zeros_like(obs)
    rf = g.rf

    T = np.arange(Kn) * dt
    R_, V_, Q_, AE, FC, FJ, W_, EF = (np.zeros((Kn, d)) for d in (3, 3, 4, 1, 3, 6, 3, 1))
    OR = np.zeros((Kn, 3)) if plant.has_obs else None
    settle_time = None
    with pr.task(f"{sc.name} (simulated s)", total=int(math.ceil(t_end))) as bar:
        shown = 0
        t0w = time.perf_counter()
        for k in range(Kn):
            tk = T[k]
            if k:
                plant.advance(tk, method=method)
            y = plant.y
            r, v = plant.rel()
            qc = y[plant.i_c + 6:plant.i_c + 10]
            R_[k], V_[k], Q_[k] = r, v, qc
            AE[k] = 2.0 * math.degrees(math.acos(min(1.0, abs(attitude_error(qc, plant.C_ref)[3]))))
            FJ[k] = y[plant.i_f:plant.i_f + 6]
            W_[k] = y[plant.i_w:plant.i_w + 3]
            EF[k] = y[plant.i_e]
            if plant.has_obs:
                ro, vo = plant.obstacle_rel()
                OR[k] = ro
                obs[0], obs_v[0] = ro, vo
            if settle_time is None and np.linalg.norm(r - rf) <= sc.settle_radius:
                settle_time = float(tk)
            if k == Kn - 1:
                break
            F, status = g.command(tk, dt, r, v, obs, obs_v, m)
            FC[k] = F
            if g.active or k == 0:
                plant.command_force_lvlh(F)
            if on_step is not None:
                on_step(k, tk, plant, status)
            adv = int(tk + dt) - shown
            if adv > 0:
                bar.advance(n=adv)
                shown += adv
    wall = time.perf_counter() - t0w
    dist = np.linalg.norm(R_ - OR, axis=1) if plant.has_obs else None
    return SimResult(
        name=sc.name, kind=sc.kind, t=T, r=R_, v=V_, q=Q_, att_err=AE[:, 0], thrust_cmd=FC,
        thrust_jets=FJ, wheel=W_, obs_r=OR, obs_dist=dist, effort_hist=EF[:, 0],
        final_range=float(np.linalg.norm(R_[-1] - rf)),
        min_obstacle_distance=None if dist is None else float(dist.min()),
        effort=float(EF[-1, 0]), settle_time=settle_time, settle_radius=sc.settle_radius,
        statuses={str(s): c for s, c in g.statuses.items()}, handover_time=g.handover_time, wall=wall,
        nfev=plant.nfev, ideal=ideal, disturbed=plant.cfg != PlantConfig.undisturbed(), plant=plant_name, notes=sc.notes,
        dissertation=dict(sc.dissertation), configuration=flown(sc))
