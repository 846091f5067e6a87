"""Dispersed Monte Carlo campaigns of the chapter 8.2 scenarios in the plant (``apogen campaign``).

One sample (``SampleTask(...)(i)``) draws its dispersions (``apogen.harness.campaign.dispersions``)
and flies the scenario with ``fly``, a copy of the closed loop of ``apogen.harness.sim.runner.run``
with the hooks the campaign needs and the plant does not have:

* **navigation error**: the guidance sees ``r + b_r + n_r``, ``v + b_v + n_v`` (LVLH; biases drawn
  once per sample, white noise per control step) and turns its LVLH command into body axes with
  an attitude estimate ``R(b_a + n_a) C_true``; the plant flies the truth, and the figures of
  merit are of the truth. The obstacle's state is passed to the guidance exactly (its sensor is
  not modelled).
* **what the guidance knows**: the nominal mass (``F = m_nom dv / dt``, ``-m_nom K x``), the
  nominal inertia in the eigenaxis hold, the nominal jet geometry in the allocation; the plant
  flies the dispersed mass and inertia and the dispersed jets (``DispersedThrusterBank``: tilt,
  scale, one jet failed off), the jets' limits stay the hardware's (Table 8-4 at the nominal mass).
  With ``failed_jet_known`` the final approach's guidance is told which jet failed: at t0, and
  every ``fault.RECHECK_S`` after, it predicts its demand and, when that needs the dead jet,
  commands an attitude that points the dead jet where it needs no thrust
  (``hold_fault_attitude``); the plant's eigenaxis law slews to it and holds it, and the guidance
  does not thrust during the slew.
* **wall budget**: the plant's derivative is wrapped so that a sample past its wall budget stops
  inside the integrator (a crawling integration included) and is recorded ``over budget``.
* **distances along the whole flight**: the closest approach to the target and the least
  distance to the obstacle are the minima over the integration, inside the integrator's steps as
  well as at the control instants (``Plant.watch_distances``: solve_ivp's dense output in the
  reference plant, a quintic Hermite of each step in the fast one). Each keep-out sphere
  (``keepouts``: the obstacle's, 100 m by default, and the target's when one is set) gives the
  sample's ``keepout_margin_m``, the least of distance minus radius; a negative margin is a sample
  that came inside a keep-out.

Results go into ``DIR``, an ``apogen.output.OwnedFolder``: every name is claimed before anything
is flown (a file of the user's there, or one changed since apogen wrote it, stops the campaign
with one line and nothing written; a folder made for a refused campaign is removed again), the
folder is locked for the campaign (a second one on it stops with one line), and the files get
the modes the umask gives. ``DIR/samples.csv``: one line per finished sample, appended and fsynced
(``ResultsFile``); on reading, rows are deduplicated by sample id and a half-written last line is
dropped (and cut off the file before anything is appended), so a campaign killed at any moment
continues with ``--resume`` with no sample lost or flown twice. ``DIR/campaign.json`` records
what the campaign is (scenario, seed, dispersions, the configuration file and its digest, the
effective guidance values) so that a resume cannot mix two campaigns; ``DIR/summary.json``
(written whole, atomically) holds ``completed``, ``sample_ids``, the success rate, the
percentiles and ``dispersed`` (false, with a note, when every sample flies the nominal scenario);
the figures are ``FIGURES``.

Engines (``execute``): in this process (``workers=1``), a local process pool, or Dask
(``dask.distributed``, optional: ``pip install apogen[cluster]``): ``scheduler="local"`` starts a
``LocalCluster`` of ``workers`` processes with one thread each, an address (``tcp://host:8786``)
connects to an existing cluster. Results are written as they complete, in any order; Dask
re-runs the task of a worker that dies (up to its ``allowed-failures``), and the file keeps one
row per sample id whatever happens.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import socket
import sys
import time
import uuid
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from apogen.config import CampaignConfig, ConfigError
from apogen.errors import ApogenError
from apogen.harness.campaign import dispersions as D
from apogen.harness.sim.fast_plant import PlantOverBudget


class CampaignError(ApogenError):
    """A campaign cannot start or continue (bad scenario, scheduler, folder)."""


class OverBudget(Exception):
    """Raised inside the integration when a sample passes its wall budget."""


RESULT_COLUMNS = ("sample_id", "status", "success", "final_range_m", "effort_mps", "closest_approach_m",
                  "min_obstacle_distance_m", "keepout_margin_m", "settle_time_s", "handover_time_s", "t_flown_s",
                  "guidance_statuses", "wall_s", "worker", "message")
COLUMNS = RESULT_COLUMNS + D.INPUT_COLUMNS
#: the figures a campaign draws
FIGURES = ("histograms.png", "final_range_vs_dispersion.png", "closest_approach.png")
#: what summary.json and the figures say of a campaign with no dispersion
NO_DISPERSION = ("no dispersion: every spread is zero, no jet failed, no navigation error and the nominal "
                 "initial state, so every sample flies the nominal scenario")
FIGURE_NOTE = "no dispersion: every sample flies the nominal scenario"
FLOAT_COLUMNS = {"final_range_m", "effort_mps", "closest_approach_m", "min_obstacle_distance_m",
                 "keepout_margin_m", "settle_time_s", "handover_time_s", "t_flown_s", "wall_s"} | \
    {c for c in D.INPUT_COLUMNS if c != "failed_jet"}


#: the obstacle's keep-out radius unless the campaign sets ``obstacle_keepout``, m (section 8.2.7's
#: path constraint)
OBSTACLE_KEEPOUT_M = 100.0


def keepouts(sc, cc: CampaignConfig) -> dict[str, float]:
    """The keep-out radii (m) a campaign of ``sc`` measures: "obstacle" where the scenario has one
    (``cc.obstacle_keepout``, default ``OBSTACLE_KEEPOUT_M``), "target" when ``cc.target_keepout``
    is set; a radius of 0 is no keep-out."""
    out = {}
    if sc.obstacle_r is not None:
        r = OBSTACLE_KEEPOUT_M if cc.obstacle_keepout is None else float(cc.obstacle_keepout)
        if r > 0.0:
            out["obstacle"] = r
    if cc.target_keepout > 0.0:
        out["target"] = float(cc.target_keepout)
    return out


# -- plants ----------------------------------------------------------------------------------------
def make_plant(kind, sc, ideal: bool, cfg, budget: float | None = None):
    """The plant a sample flies: "reference" (``apogen.harness.sim.plant_model.Plant``), "fast"
    (``apogen.harness.sim.fast_plant.FastPlant``, with the wall ``budget`` in s enforced inside its
    C integrator), or a callable ``(scenario, ideal, cfg) -> plant`` with the reference plant's
    interface."""
    if callable(kind):
        return kind(sc, ideal, cfg)
    if kind == "reference":
        from apogen.harness.sim.plant_model import Plant

        return Plant(sc, ideal=ideal, cfg=cfg)
    if kind == "fast":
        from apogen.harness.sim import fast_plant

        return fast_plant.FastPlant(sc, ideal=ideal, cfg=cfg, budget_s=budget)
    raise CampaignError(f"unknown plant {kind!r} (reference or fast)")


# -- one sample --------------------------------------------------------------------------------------
def dispersed_scenario(sc, d: D.Draw, initial: str = "nominal"):
    """The scenario with the sample's initial relative state, mass and inertia."""
    from apogen.harness.sim.environment import initial_state
    from apogen.harness.sim.relative import lvlh_to_eci, relative_lvlh
    from apogen.harness.sim.scenarios import KM

    yt = initial_state(np.array(sc.target_r) * KM, np.array(sc.target_v) * KM, sc.q_target)
    if initial == "section_8_1":
        r, v = np.array(d.dr0), np.array(d.dv0)
    else:
        yc = np.concatenate([np.array(sc.chaser_r) * KM, np.array(sc.chaser_v) * KM])
        r0, v0 = relative_lvlh(yt, yc)
        r, v = r0 + np.array(d.dr0), v0 + np.array(d.dv0)
    rc, vc = lvlh_to_eci(yt, r, v)
    return replace(sc, chaser_r=tuple(rc / KM), chaser_v=tuple(vc / KM), mass=float(d.mass),
                   inertia=D.dispersed_inertia(sc.inertia, d.inertia_scale))


def fly(sc, cc: CampaignConfig, d: D.Draw, noise_rng: np.random.Generator, *, plant="reference",
        budget: float | None = None, method: str = "DOP853") -> dict:
    """Fly one dispersed sample (``sc`` nominal, with its ``gen_dir`` resolved). Returns the
    figures of merit: status "ok", "over budget" or "error", final range, effort, closest approach
    (least |r|) and least obstacle distance over the whole flight (as far as it was flown), the
    keep-out margin (``keepouts``; NaN without a keep-out), settling time, guidance statuses."""
    from apogen.harness.check.reference import lvlh
    from apogen.harness.sim import fault
    from apogen.harness.sim.attitude import quat_to_dcm
    from apogen.harness.sim.environment import PlantConfig
    from apogen.harness.sim.runner import FAR, Guidance
    from apogen.harness.sim.scenarios import periods

    t_wall0 = time.perf_counter()
    budget = float(cc.wall_budget if budget is None else budget)
    deadline = t_wall0 + budget
    m_nom = float(sc.mass)
    J_nom = tuple(tuple(float(x) for x in row) for row in np.asarray(sc.inertia, float))
    if cc.dt is not None:  # (the APF/AAPF impulse bound is the caller's: `campaign` uses with_period)
        sc = replace(sc, dt=float(cc.dt))
    dt = float(sc.dt)
    t_end = float(sc.t_end if cc.t_end is None else cc.t_end)
    ideal = bool(cc.ideal)
    pcfg = PlantConfig.undisturbed() if cc.undisturbed else None
    psc = dispersed_scenario(sc, d, cc.initial)
    p = make_plant(plant, psc, ideal, pcfg, budget)
    if D.supports_actuator_dispersions(p):
        from apogen.harness.sim.actuators import ThrusterConfig

        p.bank = D.DispersedThrusterBank(ThrusterConfig(mass=m_nom), D.jet_matrix(d), ideal=ideal)
        p.wheels, p._wheels_ff = D.friction_wheels(p.wheels.config, d.friction_scale, ideal)
    elif any(s != 1.0 for s in d.jet_scale) or any(any(t) for t in d.jet_tilt):
        raise CampaignError("this plant has no jet hook (bank); jet dispersions need the reference plant")
    if hasattr(p, "_J"):
        p._J = J_nom  # the eigenaxis hold knows the nominal inertia
    if hasattr(p, "rhs"):
        rhs0 = p.rhs
        count = [0]

        def rhs(t, y):
            count[0] += 1
            if not count[0] & 63 and time.perf_counter() > deadline:
                raise OverBudget
            return rhs0(t, y)

        p.rhs = rhs
    radii = keepouts(sc, cc)
    p.watch_distances([(p.i_c, None)] + ([(p.i_c, p.i_o)] if p.has_obs else []))

    Kn = periods(dt, t_end) + 1
    g = Guidance(sc, p)
    obs = np.full((max(g.n_obs, 1), 3), FAR)
    obs_v = np.zeros_like(obs)
    rf = g.rf
    pb, vb, ab = (np.asarray(x) for x in (d.nav_pos_bias, d.nav_vel_bias, d.nav_att_bias))
    pn, vn, an = (np.asarray(x) for x in (cc.nav_pos_noise_std, cc.nav_vel_noise_std, cc.nav_att_noise_std))
    att_nav = bool(np.any(ab) or np.any(an))
    out = {"status": "ok", "message": "", "final_range_m": math.nan, "effort_mps": math.nan,
           "closest_approach_m": math.nan, "min_obstacle_distance_m": math.nan, "keepout_margin_m": math.nan,
           "settle_time_s": None, "handover_time_s": None, "t_flown_s": 0.0}
    r = np.full(3, math.nan)
    tk = 0.0
    fault_known = bool(cc.failed_jet_known and d.failed_jet)
    slewing, next_check = False, 0.0
    try:
        for k in range(Kn):
            tk = k * dt
            if k:
                if time.perf_counter() > deadline:
                    raise OverBudget
                p.advance(tk, method=method)
            r, v = p.rel()
            rng_ = float(np.linalg.norm(r - rf))
            if p.has_obs:
                obs[0], obs_v[0] = p.obstacle_rel()
            if out["settle_time_s"] is None and rng_ <= sc.settle_radius:
                out["settle_time_s"] = float(tk)
            out["t_flown_s"] = float(tk)
            if k == Kn - 1:
                break
            # navigation: what the guidance sees (noise drawn every step, used or not)
            e_r, e_v, e_a = (noise_rng.normal(0.0, 1.0, 3) for _ in range(3))
            r_n, v_n = r + pb + pn * e_r, v + vb + vn * e_v
            if fault_known and not slewing and tk >= next_check - 1e-9:
                slewing = hold_fault_attitude(p, g, d.failed_jet, tk, r_n, v_n, dt, t_end)
                next_check = tk + fault.RECHECK_S
            F, _ = g.command(tk, dt, r_n, v_n, obs, obs_v, m_nom)
            if slewing:  # no thrust until the commanded attitude is reached
                slewing = not fault.slewed(p.y[p.i_c + 6:p.i_c + 10], p.y[p.i_c + 10:p.i_c + 13], p._q_ref)
                F = np.zeros(3) if slewing else F
            if g.active or k == 0:
                if att_nav and hasattr(p, "bank"):
                    C_l, _ = lvlh(p.y[0:3], p.y[3:6])
                    C_true = quat_to_dcm(p.y[p.i_c + 6:p.i_c + 10])
                    C_est = D._rot(ab + an * e_a) @ C_true
                    p.bank.command(p.t, C_est @ (C_l.T @ F))
                else:
                    p.command_force_lvlh(F)
    except (OverBudget, PlantOverBudget):
        out["status"] = "over budget"
        out["message"] = f"wall budget {budget:g} s passed at t = {getattr(p, 't', tk):g} s simulated"
    except (RuntimeError, ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
        out["status"] = "error"
        out["message"] = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
    if out["status"] == "ok":
        out["final_range_m"] = float(np.linalg.norm(r - rf))
    out["effort_mps"] = float(p.y[p.i_e]) if hasattr(p, "i_e") else math.nan
    dist = [float(x) if math.isfinite(x) else math.nan for x in p.min_distance]
    out["closest_approach_m"] = dist[0]
    if p.has_obs:
        out["min_obstacle_distance_m"] = dist[1]
    margins = [out[col] - radii[name] for name, col in (("target", "closest_approach_m"),
                                                        ("obstacle", "min_obstacle_distance_m")) if name in radii]
    if margins:
        out["keepout_margin_m"] = min(margins)
    out["handover_time_s"] = g.handover_time
    out["guidance_statuses"] = json.dumps({str(s): c for s, c in sorted(g.statuses.items())})
    out["wall_s"] = time.perf_counter() - t_wall0
    return out


def hold_fault_attitude(p, g, jet: int, tk: float, r, v, dt: float, t_end: float) -> bool:
    """The final approach's guidance ``g`` (an lq ``Guidance``), told that jet ``jet`` failed,
    checks the attitude the plant ``p`` holds at tk (s): from the navigated state r, v (LVLH, m,
    m/s) it predicts its demand over [tk, t_end) at the period dt (s) and, when that demand needs
    the dead jet (``apogen.harness.sim.fault.fault_attitude``), commands the plant's eigenaxis law
    to a new attitude. Returns whether it did (the slew then starts)."""
    from apogen.harness.check.reference import lvlh
    from apogen.harness.sim import fault
    from apogen.harness.sim.attitude import quat_to_dcm

    sc = g.sc

    def gain(t):
        tau = sc.tf if sc.lq_horizon == "receding" else max(sc.tf - tk - t, 0.0)
        status, _, K = g.gain(tau)
        if status != 0:
            raise RuntimeError(f"{sc.name}: lq gain returned status {status} at tau = {tau:g} s")
        return K

    if sc.lq_horizon == "receding":  # one gain for the whole prediction
        gain = gain(0.0)

    n = float(g.gain.entry["generation_parameters"]["n"])
    C_l, _ = lvlh(p.y[0:3], p.y[3:6])
    q, _ = fault.fault_attitude(jet, p._q_ref, C_l, gain, n, np.concatenate([r, v]), dt, t_end - tk,
                                fault.TOLERANCE)
    if np.array_equal(q, np.asarray(p._q_ref, float)):
        return False
    p._q_ref = tuple(float(x) for x in q)
    p.C_ref = quat_to_dcm(q)
    return True


def success(row: dict, radius: float, clearance: float) -> bool:
    """ok, final range within ``radius`` and (obstacle runs) at least ``clearance`` from the obstacle."""
    if row["status"] != "ok":
        return False
    fr = _f(row["final_range_m"])
    if not (fr <= radius):
        return False
    mo = _f(row["min_obstacle_distance_m"])
    return not (math.isfinite(mo) and mo < clearance)


def _f(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


@dataclass
class SampleTask:
    """Picklable per-sample job: ``SampleTask(...)(i)`` draws sample i and flies it; returns the
    results row (a dict of ``COLUMNS``). ``scenario`` has its ``gen_dir`` resolved by the caller
    (so that no worker generates guidance)."""

    scenario: object
    cc: CampaignConfig
    seed: int
    plant: object = "reference"

    def __call__(self, i: int) -> dict:
        d = D.draw(self.cc, self.seed, i, nominal_mass=float(self.scenario.mass))
        _, noise = D.streams(self.seed, i)
        res = fly(self.scenario, self.cc, d, noise, plant=self.plant)
        radius = self.cc.success_radius if self.cc.success_radius is not None else self.scenario.settle_radius
        row = {"sample_id": int(i), **res, "success": success(res, radius, self.cc.min_clearance),
               "worker": f"{socket.gethostname()}:{os.getpid()}"}
        row.update(d.inputs())
        return {c: row.get(c) for c in COLUMNS}


# -- the results file --------------------------------------------------------------------------------
def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""  # NaN (not applicable) and inf: empty cell
    return str(v)


class ResultsFile:
    """``DIR/samples.csv``: a header, then one row per finished sample, each appended and fsynced
    through the campaign's ``folder`` (an ``apogen.output.OwnedFolder``; None: read only).
    ``read`` drops a half-written last line and keeps the first row of each sample id."""

    def __init__(self, path, folder=None):
        self.path = Path(path)
        self.folder = folder

    def read(self, repair: bool = False) -> dict[int, dict]:
        """{sample id: row} of the complete rows. ``repair``: cut a half-written tail off the file."""
        if not self.path.exists():
            return {}
        raw = self.path.read_bytes()
        end = raw.rfind(b"\n") + 1  # bytes after the last newline: a line cut short
        if repair and end < len(raw):
            self.folder.write_bytes(self.path.name, raw[:end])
        text = raw[:end].decode("utf-8", errors="replace")
        rows: dict[int, dict] = {}
        reader = csv.reader(io.StringIO(text))
        header = next(reader, None)
        if header is None:
            return {}
        if tuple(header) != COLUMNS:
            raise CampaignError(f"{self.path}: not a samples file of this apogen (its columns differ)")
        for cells in reader:
            if len(cells) != len(COLUMNS):
                continue
            row = dict(zip(COLUMNS, cells))
            try:
                i = int(row["sample_id"])
            except ValueError:
                continue
            if i in rows:
                continue
            rows[i] = _parse(row)
        return rows

    def start(self) -> None:
        """Write the header into a new or empty file."""
        if not self.path.exists() or self.path.stat().st_size == 0:
            self.folder.write_text(self.path.name, ",".join(COLUMNS) + "\n")

    def append(self, row: dict) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow([_cell(row.get(c)) for c in COLUMNS])
        self.folder.append_text(self.path.name, buf.getvalue())


def _parse(row: dict) -> dict:
    out = dict(row)
    for c in FLOAT_COLUMNS:
        out[c] = None if row[c] == "" else _f(row[c])
    out["sample_id"] = int(row["sample_id"])
    out["success"] = row["success"] == "1"
    out["failed_jet"] = int(row["failed_jet"]) if row["failed_jet"] else 0
    return out


def _json(data) -> str:
    return json.dumps(data, indent=1, default=_json_default, allow_nan=True) + "\n"


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return repr(o)


# -- summary and figures -----------------------------------------------------------------------------
def _finite_or_none(x):
    return x if isinstance(x, (int, float)) and math.isfinite(x) else None


def _stats(vals) -> dict:
    from apogen.harness.campaign.runner import summarize

    s = summarize([v for v in vals if v is not None])
    return {k: (_finite_or_none(v) if isinstance(v, float) else v) for k, v in s.items()}


def summary(rows: dict[int, dict], meta: dict) -> dict:
    """The campaign summary: completed, sample_ids, success rate, statuses and the statistics
    (``apogen.harness.campaign.runner.summarize``: mean, median, std, p5..p95, min, max) of the
    final range, effort, closest approach, obstacle distance, settling time and wall time, the
    final range over the samples that ended ok; ``keepout_violations``, the samples (any status:
    the flight as far as it went) whose keep-out margin is negative, and ``min_keepout_margin_m``,
    the least margin (None without a keep-out)."""
    ids = sorted(rows)
    rs = [rows[i] for i in ids]
    n = len(rs)
    ok = [r for r in rs if r["status"] == "ok"]
    n_succ = sum(1 for r in rs if r["success"])
    by_status: dict[str, int] = {}
    for r in rs:
        by_status[r["status"]] = by_status.get(r["status"], 0) + 1
    margins = [m for r in rs if (m := r["keepout_margin_m"]) is not None and math.isfinite(m)]
    return {
        **meta, "completed": n, "sample_ids": ids, "successes": n_succ,
        "success_rate": (n_succ / n) if n else None, "statuses": by_status,
        "final_range_m": _stats([r["final_range_m"] for r in ok]),
        "effort_mps": _stats([r["effort_mps"] for r in ok]),
        "closest_approach_m": _stats([r["closest_approach_m"] for r in ok]),
        "min_obstacle_distance_m": _stats([r["min_obstacle_distance_m"] for r in ok]),
        "keepout_violations": sum(1 for m in margins if m < 0.0),
        "min_keepout_margin_m": min(margins) if margins else None,
        "settle_time_s": _stats([r["settle_time_s"] for r in ok]),
        "wall_s": _stats([r["wall_s"] for r in rs]),
        "failed_jet_success_rate": _by_jet(rs),
    }


def _by_jet(rs) -> dict:
    out = {}
    for j in sorted({r["failed_jet"] for r in rs}):
        sub = [r for r in rs if r["failed_jet"] == j]
        out[str(j)] = {"n": len(sub), "success_rate": sum(r["success"] for r in sub) / len(sub)}
    return out


#: the dispersed inputs the final range is plotted against (label, function of a row)
_AGAINST = (
    ("initial offset |dr0| (m)", lambda r: math.sqrt(sum((r[f"dr0_{a}"] or 0.0) ** 2 for a in "xyz"))),
    ("initial rate offset |dv0| (m/s)", lambda r: math.sqrt(sum((r[f"dv0_{a}"] or 0.0) ** 2 for a in "xyz"))),
    ("chaser mass (kg)", lambda r: r["mass"]),
    ("navigation position bias |b_r| (m)", lambda r: math.sqrt(sum((r[f"nav_pos_bias_{a}"] or 0.0) ** 2 for a in "xyz"))),
    ("largest jet tilt (rad)", lambda r: r["jet_tilt_max"]),
    ("failed jet (0 = none)", lambda r: r["failed_jet"]),
)


def figures(rows: dict[int, dict], folder, title: str, *, obstacle: bool = True, note: str | None = None,
            settle_radius: float | None = None, keepouts: dict | None = None) -> list[str]:
    """Three labelled PNGs into ``folder`` (an ``apogen.output.OwnedFolder``; ``FIGURES``):
    histograms (final range, effort, settling time), the final range against each dispersed input
    that varies, and the closest-approach distribution (to the obstacle too when the scenario has
    one, ``obstacle``), with the keep-out radius of ``keepouts`` (``keepouts()``) marked. ``note``:
    a line every figure shows under its title (e.g. ``NO_DISPERSION``). Returns the paths."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    ok = [rows[i] for i in sorted(rows) if rows[i]["status"] == "ok"]
    files = []

    def new(width, n):
        fig = Figure(figsize=(width, 3.9 if note else 3.6), layout="constrained")
        FigureCanvasAgg(fig)
        return fig, fig.subplots(1, n, squeeze=False)[0]

    def save(fig, name):
        fig.suptitle(title + (f"\n{note}" if note else ""), fontsize=10)
        files.append(str(folder.savefig(fig, name, dpi=100)))

    def hist(ax, vals, label, empty):
        a = np.array([v for v in vals if v is not None and math.isfinite(v)], float)
        ax.set_xlabel(label)
        ax.set_ylabel("samples (count)")
        if a.size:
            ax.hist(a, bins=min(30, max(5, a.size // 3)), color="tab:blue", edgecolor="black", linewidth=0.4)
            ax.yaxis.get_major_locator().set_params(integer=True)
            ax.set_title(f"median {np.median(a):.4g}, n = {a.size}", fontsize=9)
        else:
            ax.text(0.5, 0.5, empty, ha="center", va="center", transform=ax.transAxes, fontsize=9)
            ax.set_xticks([]), ax.set_yticks([])
            ax.set_title("no data", fontsize=9)

    fig, axes = new(12, 3)
    none_ok = "no sample ended ok"
    hist(axes[0], [r["final_range_m"] for r in ok], "final range (m)", none_ok)
    hist(axes[1], [r["effort_mps"] for r in ok], "effort, delivered delta-v (m/s)", none_ok)
    within = f" within {settle_radius:g} m" if settle_radius is not None else ""
    hist(axes[2], [r["settle_time_s"] for r in ok], "settling time (s)",
         f"no sample settled{within}" if ok else none_ok)
    save(fig, FIGURES[0])

    varying = [(lab, fn) for lab, fn in _AGAINST if len({fn(r) for r in ok}) > 1] or list(_AGAINST[:1])
    fig, axes = new(max(4.2 * len(varying), 6.0), len(varying))
    for ax, (lab, fn) in zip(axes, varying):
        ax.scatter([fn(r) for r in ok], [r["final_range_m"] for r in ok], s=10, color="tab:blue")
        ax.set_xlabel(lab)
        ax.set_ylabel("final range (m)")
        ax.set_title(f"final range against {lab.split(' (')[0]}", fontsize=9)
        if not ok:
            ax.text(0.5, 0.5, none_ok, ha="center", va="center", transform=ax.transAxes, fontsize=9)
    save(fig, FIGURES[1])

    def keepout(ax, radius):
        if radius is not None:
            ax.axvline(radius, color="tab:red", linestyle="--", label=f"keep-out {radius:g} m")
            ax.legend(fontsize=8)

    keepouts = keepouts or {}
    fig, axes = new(8 if obstacle else 6, 2 if obstacle else 1)
    hist(axes[0], [r["closest_approach_m"] for r in ok], "closest approach to the target (m)", none_ok)
    keepout(axes[0], keepouts.get("target"))
    if obstacle:
        hist(axes[1], [r["min_obstacle_distance_m"] for r in ok], "closest approach to the obstacle (m)", none_ok)
        keepout(axes[1], keepouts.get("obstacle"))
    save(fig, FIGURES[2])
    return files


# -- engines -----------------------------------------------------------------------------------------
def _dask():
    try:
        import distributed
    except ImportError:
        raise CampaignError("--scheduler needs dask.distributed: pip install 'apogen[cluster]'") from None
    return distributed


def dask_client(scheduler: str, workers: int, timeout: float = 5.0):
    """(client, cluster or None). ``scheduler``: "local" (a LocalCluster of ``workers`` processes,
    one thread each) or the address of an existing scheduler."""
    distributed = _dask()
    if scheduler == "local":
        cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                           dashboard_address=None, silence_logs=40)
        return distributed.Client(cluster), cluster
    _probe(scheduler, timeout)
    try:
        return distributed.Client(scheduler, timeout=timeout), None
    except (OSError, TimeoutError, ValueError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CampaignError(f"cannot reach the scheduler {scheduler!r}: {msg}") from None


def _probe(address: str, timeout: float) -> None:
    """Fail at once, in one line, when nothing listens at a tcp:// (or tls://) address."""
    from urllib.parse import urlsplit

    u = urlsplit(address if "://" in address else f"tcp://{address}")
    if u.scheme not in ("tcp", "tls"):
        return  # another transport (inproc, ucx, ...): let dask try
    try:
        host, port = u.hostname, u.port
    except ValueError:
        host = port = None
    if not host or not port:
        raise CampaignError(f"--scheduler {address!r}: not local or an address like tcp://host:8786")
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        raise CampaignError(f"cannot reach the scheduler {address!r}: {exc.strerror or exc}") from None


def execute(task, ids, on_result, *, scheduler: str | None = None, workers: int = 1, client=None):
    """Run ``task(i)`` for every id, calling ``on_result(row)`` as each one finishes (any order).
    ``client``: an existing ``dask.distributed.Client`` (tests); ``scheduler`` "local" or an
    address: Dask; otherwise ``workers`` > 1: a local process pool, else this process."""
    ids = list(ids)
    if client is not None or scheduler:
        distributed = _dask()
        own = None
        if client is None:
            client, own = dask_client(scheduler, workers)
        try:
            tag = uuid.uuid4().hex[:12]
            futures = [client.submit(task, i, key=f"apogen-sample-{i}-{tag}", pure=False, retries=1)
                       for i in ids]
            for fut in distributed.as_completed(futures):
                on_result(fut.result())
                fut.release()
        finally:
            if own is not None:
                client.close()
                own.close()
        return
    if workers > 1:
        import concurrent.futures as cf

        from apogen.harness.campaign.runner import local_executor

        with local_executor(workers) as ex:
            futs = [ex.submit(task, i) for i in ids]
            try:
                for f in cf.as_completed(futs):
                    on_result(f.result())
            except BaseException:
                for f in futs:
                    f.cancel()
                raise
        return
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        for i in ids:
            on_result(task(i))


# -- the campaign --------------------------------------------------------------------------------------
def campaign(scenario: str, samples: int, out, *, seed: int = 2011, cc: CampaignConfig | None = None,
             scheduler: str | None = None, workers: int = 1, resume: bool = False, plant="reference",
             progress=True, client=None, figures_too: bool = True, project=None, table: str | None = None,
             warn: bool = False) -> dict:
    """Fly samples 0 .. samples-1 of ``scenario`` (a ``SCENARIOS`` key) under ``cc``; results into
    the folder ``out`` (module doc). ``resume``: keep the rows already in ``out/samples.csv`` and
    fly only the missing ids (the folder must hold the same campaign, written by apogen).
    ``project``: the configuration flown (an ``apogen.project.Project``; None: the built-in
    defaults); ``table``: the name of cc's [campaign.NAME] table, for messages (default: the
    scenario's). ``progress``: True, False or an ``apogen.progress.Progress``. ``warn``: a campaign
    without dispersion says so on stderr once the checks have passed. Every check is made before
    anything is generated, flown or written. Returns the summary (also ``out/summary.json``)."""
    from apogen.harness.sim.scenarios import (SCENARIOS, check_span, flown, precision_note, with_period,
                                              with_project)
    from apogen.output import OwnedFolder
    from apogen.progress import Progress

    if scenario not in SCENARIOS:
        raise CampaignError(f"unknown scenario {scenario!r}; one of {', '.join(SCENARIOS)}")
    if samples < 1:
        raise CampaignError(f"--samples must be at least 1, got {samples}")
    cc = cc or CampaignConfig()
    table = table or scenario
    sc = SCENARIOS[scenario]
    D.check_spreads(cc, sc.mass)
    if cc.obstacle_keepout is not None and sc.obstacle_r is None:
        raise ConfigError(f"campaign.{table}.obstacle_keepout: {scenario} has no obstacle")
    if cc.failed_jet_known and sc.kind != "lq":
        raise ConfigError(f"campaign.{table}.failed_jet_known: the guidance of {scenario} has no answer to a failed "
                          "jet (the final approach's has: a commanded attitude)")
    if cc.dt is not None and sc.kind in ("apf", "aapf"):
        sc = with_period(sc, cc.dt)  # the impulse bound follows the period: another cached generation
    sc = with_project(sc, project)
    check_span(sc, cc.dt, cc.t_end, (f"campaign.{table}.dt", f"campaign.{table}.t_end"), error=ConfigError)
    info = flown(sc)
    meta = {"scenario": scenario, "seed": int(seed), "dispersions": asdict(cc),
            "plant": plant if isinstance(plant, str) else repr(plant),
            "configuration": {k: info[k] for k in ("path", "sha256", "source")}, "guidance": info.get("guidance"),
            "dispersed": cc.dispersed, "keepout_radii_m": keepouts(sc, cc)}
    if not cc.dispersed:
        meta["dispersion_note"] = NO_DISPERSION
    pr = progress if isinstance(progress, Progress) else Progress(quiet=not progress)
    with OwnedFolder(out, what="campaign") as folder:
        folder.claim(["campaign.json", "samples.csv", "summary.json", *(FIGURES if figures_too else ())])
        results = ResultsFile(folder.path("samples.csv"), folder)
        same_keys = ("scenario", "seed", "dispersions", "guidance")
        if folder.owned("campaign.json"):
            old = json.loads(folder.path("campaign.json").read_text(encoding="utf-8"))
            if not resume:
                raise CampaignError(f"--out {out} already holds a campaign; add --resume to continue it "
                                    "or choose another folder")
            if {k: old.get(k) for k in same_keys} != json.loads(_json({k: meta[k] for k in same_keys})):
                raise CampaignError(f"--out {out} holds another campaign (scenario, seed, dispersions or "
                                    "guidance values differ)")
        elif resume and results.path.exists():
            raise CampaignError(f"--out {out}: samples.csv without campaign.json; cannot tell what it is")
        own_client = own_cluster = None
        if client is None and scheduler:  # connect before anything is written: an unreachable one fails here
            own_client, own_cluster = dask_client(scheduler, workers)
            client = own_client
        if warn and not cc.dispersed:
            where = f"{info['path']} [campaign.{table}]" if info["path"] else "the built-in defaults"
            print(f"apogen: warning: this campaign has no dispersion ({where}): every sample flies the nominal "
                  "scenario; `apogen init` writes the documented dispersion set as commented [campaign.NAME] "
                  "tables", file=sys.stderr)
        if precision_note(sc.project):
            pr.log(precision_note(sc.project))
        try:
            return _campaign(sc, scenario, samples, folder, results, meta, seed, cc, workers, plant, pr, client,
                             figures_too)
        finally:
            if own_client is not None:
                own_client.close()
            if own_cluster is not None:
                own_cluster.close()


def _campaign(sc, scenario, samples, folder, results, meta, seed, cc, workers, plant, pr, client, figures_too):
    from apogen.harness.sim.scenarios import guidance_dir

    with pr:
        sc = replace(sc, gen_dir=guidance_dir(sc, progress=pr))
        if not folder.owned("campaign.json"):
            folder.write_text("campaign.json", _json(meta))
        done = results.read(repair=True)
        todo = [i for i in range(samples) if i not in done]
        task = SampleTask(sc, cc, int(seed), plant)
        if done:
            pr.log(f"campaign {scenario}: {len(done)} samples on file, {len(todo)} to fly")
        results.start()
        with pr.task(f"campaign {scenario} (samples)", total=len(todo)) as bar:
            def on_result(row):
                if row["sample_id"] in done:  # a retried task that had already reported
                    return
                results.append(row)
                done[row["sample_id"]] = _parse({c: _cell(row.get(c)) for c in COLUMNS})
                bar.advance(f"#{row['sample_id']} {row['status']}")

            if todo:
                execute(task, todo, on_result, workers=workers, client=client)
    rows = results.read()
    meta["samples_requested"] = int(samples)
    rows = {i: r for i, r in rows.items() if i < samples}
    summ = summary(rows, meta)
    if figures_too:
        title = (f"{scenario}: {summ['completed']} samples, seed {seed}, success "
                 f"{100 * (summ['success_rate'] or 0):.1f} %")
        files = figures(rows, folder, title, obstacle=sc.obstacle_r is not None, settle_radius=sc.settle_radius,
                        note=None if cc.dispersed else FIGURE_NOTE, keepouts=meta["keepout_radii_m"])
        summ["figures"] = [Path(f).name for f in files]
    folder.write_text("summary.json", _json(summ))
    return summ


def main(args) -> int:
    """``apogen campaign``: args.scenario, samples, scheduler, workers, seed, out, resume, config
    (None: apogen.toml in the working folder, else the built-in defaults), name (the
    [campaign.NAME] table; default the scenario's name), quiet, plant."""
    from apogen import project
    from apogen.config import campaign_config
    from apogen.harness.sim.scenarios import describe

    proj = project.load(getattr(args, "config", None))
    name = getattr(args, "name", None) or args.scenario
    cc = campaign_config(proj.path, name)
    summ = campaign(args.scenario, args.samples, args.out, seed=args.seed, cc=cc, scheduler=args.scheduler,
                    workers=args.workers, resume=args.resume, plant=getattr(args, "plant", "reference"),
                    progress=not getattr(args, "quiet", False), project=proj, table=name, warn=True)
    fr = summ["final_range_m"]
    rate = summ["success_rate"]
    print(f"{args.scenario}: {summ['completed']} samples, success {100 * rate:.1f} %, statuses {summ['statuses']}, "
          f"final range median {fr['median']} m, p95 {fr['p95']} m; closest approach min "
          f"{summ['closest_approach_m']['min']} m"
          + (f"; {summ['keepout_violations']} inside a keep-out (least margin {summ['min_keepout_margin_m']:.4g} m)"
             if summ["min_keepout_margin_m"] is not None else "")
          + ("" if summ["dispersed"] else " (no dispersion)") + f"; wrote {Path(args.out) / 'summary.json'}")
    print(f"  {describe({**summ['configuration'], 'guidance': summ['guidance']})}")
    return 0
