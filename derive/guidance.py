"""APF and adaptive APF guidance as kernels with state (chapters 5 and 6; docs/derivations.md section 7).

Per model (CWH translation, SAA attitude) and method there is an init kernel (sets the state)
and a step kernel (one control instant: the firing test, the impulse under the actuator bound
and, for the AAPF, the estimates carried to the next instant). The mathematics is that of
:mod:`derive.apf` (potential, gradient and rate by differentiation, Y + Z as a Jacobian);
this module adds the pieces the text leaves to the implementation:

- the actuator bound: a 2-norm bound on the velocity change (CWH), a per-axis bound on the
  torque that realises it over one control period, compensation included (SAA);
- the estimates integrated between control instants: classical RK4 with a fixed number of
  steps over the predicted coast (state and estimates together), each step followed by the
  projection (6-4) on the box [theta_min, theta_max];
- the hand-over region near the goal where (Y + Z) loses rank.

Nothing here knows about C: the kernels are straight-line IR over SymPy expressions.
"""
from __future__ import annotations

import dataclasses

import sympy as sp

from apogen.derive import envelope, apf, cwh, saa
from apogen.derive.ir import Arg, Guard, Kernel, State, let, let_matrix
from apogen.derive.linalg import conditioned_inverse, norm1

#: scaling and squaring of the SAA init's matrix exponential: ||A T||_1 <= EXPM_LIMIT is
#: scaled by 2^-EXPM_SQUARINGS to <= 1/16, where a degree-EXPM_DEGREE Taylor polynomial is
#: exact to far below double rounding (remainder < 1e-21)
EXPM_SQUARINGS = 10
EXPM_DEGREE = 10
EXPM_LIMIT = 64.0


class _Model:
    """What the guidance needs from a model: names, units and the coasting dynamics."""

    def __init__(self, name: str, cfg, inertia=None):
        self.name, self.cfg = name, cfg
        self.q, self.v = ("r", "v") if name == "cwh" else ("alpha", "rate")
        self.qu, self.vu = ("m", "m/s") if name == "cwh" else ("rad", "rad/s")
        self.J = saa._exact(inertia) if inertia is not None else None

    def blocks(self, p: sp.Matrix) -> tuple[sp.Matrix, sp.Matrix]:
        """(A21, A22) of the coast q_dd = A21 q + A22 q_d; p = [n] (CWH) or omega_t (SAA)."""
        if self.name == "cwh":
            A, _ = cwh.system_matrices(p[0])
            return A[3:, :3], A[3:, 3:]
        A21, A22, _ = saa.linearised_blocks(self.J, p)  # linearised, compensated coast
        return A21, A22

    def comp(self, w: sp.Matrix) -> sp.Matrix:
        """Torque that holds the chaser on the tumbling target: omega_t x J omega_t."""
        return saa.skew(w) * self.J * w


def _vec(name: str, units: str, doc: str, role: str, n: int = 3) -> Arg:
    return Arg(name, (n,), units, doc, role)


def _omega_arg(doc: str) -> Arg:
    b = envelope.ANGULAR_RATE
    return Arg("omega_t", (3,), "rad/s", f"{doc}, |.| <= {b:g} per element", "parameter", bound=(-b, b))


def _horizon_arg() -> Arg:
    lo, hi = envelope.HORIZON_MIN_S, envelope.AAPF_HORIZON_MAX_S
    return Arg("T", (), "s", f"transfer time of the velocity profile, {lo:g} to {hi:g} (and ||A T||_1 <= "
               f"{EXPM_LIMIT:g})", "time", bound=(lo, hi))


def _flat(m: sp.Matrix) -> sp.Matrix:
    return sp.Matrix(list(m))


def _symmetric(m: sp.Matrix) -> sp.Matrix:
    return (m + m.T) / 2


def _obstacle_args(mdl: _Model) -> list[Arg]:
    n = mdl.cfg.n_obstacles
    if n == 0:
        return []
    return [Arg("obs", (n, 3), mdl.qu, "obstacle positions, one row per obstacle", "target"),
            Arg("obs_v", (n, 3), mdl.vu, "obstacle rates, one row per obstacle", "target")]


def _apf_symbols(mdl: _Model, x: sp.Matrix, xd: sp.Matrix, xf: sp.Matrix, xfd: sp.Matrix,
                 obs_args: list[Arg], psi_scale: float = 1.0) -> apf.ApfSymbols:
    n, c = mdl.cfg.n_obstacles, mdl.cfg
    N = sp.Matrix(c.shape).applyfunc(lambda v: sp.Rational(v))
    if obs_args:
        O, Od = obs_args[0].matrix(), obs_args[1].matrix()
        obs = [O[i, :].T for i in range(n)]
        obsd = [Od[i, :].T for i in range(n)]
    else:
        obs, obsd = [], []
    return apf.ApfSymbols(x=x, xd=xd, xf=xf, xfd=xfd, obs=obs, obsd=obsd, P=sp.eye(3), Ns=[N] * n,
                          psi=[sp.Float(c.psi) * sp.Float(psi_scale)] * n, sigma=[sp.Float(c.sigma)] * n,
                          k=sp.Float(c.k))


def _impulse(mdl: _Model, D: sp.Matrix, fire: sp.Symbol, dt, w) -> tuple[list, dict, sp.Expr]:
    """The bounded velocity change (and SAA torque) of a desired change D; effort increment."""
    bound = sp.Float(mdl.cfg.bound)
    if mdl.name == "cwh":
        nrm = sp.Symbol("d_norm", real=True)
        scale = sp.Symbol("d_scale", real=True)
        st = let([(nrm, sp.sqrt(sum(d**2 for d in D))), (scale, bound / sp.Max(nrm, bound))],
                 "||dv||_2 <= bound: the same direction, shortened")
        sdv, dv = let_matrix("dv_out", fire * scale * D, "the velocity change (zero when coasting)")
        return [st, sdv], {"dv": dv}, norm1(dv)
    comp = mdl.comp(w)
    sc, comp = let_matrix("comp", comp, "compensation torque omega_t x J omega_t")
    traw = comp + mdl.J * D / dt
    tcl = traw.applyfunc(lambda v: sp.Max(sp.Min(v, bound), -bound))
    st, tcl = let_matrix("tau_cl", tcl, "torque that realises D over one period, |tau_i| <= bound")
    tau = comp + fire * (tcl - comp)
    stau, tau = let_matrix("tau_out", tau, "commanded torque over the period (compensation alone when coasting)")
    dw = fire * mdl.J.inv() * (tcl - comp) * dt  # exactly zero when coasting
    sdw, dw = let_matrix("dw_out", dw, "the rate change the torque realises over the period")
    return [sc, st, stau, sdw], {"dw": dw, "tau": tau}, norm1(tau) * dt


def _outputs(mdl: _Model) -> list[Arg]:
    if mdl.name == "cwh":
        return [_vec("dv", "m/s", "velocity change to apply now", "output")]
    return [_vec("dw", "rad/s", "rate change realised by tau over the period", "output"),
            _vec("tau", "N m", "torque to command over the period, compensation included", "output")]


def _effort_member(mdl: _Model) -> Arg:
    units = "m/s" if mdl.name == "cwh" else "N m s"
    what = "sum of ||dv||_1" if mdl.name == "cwh" else "integral of ||tau||_1 dt"
    return Arg("effort", (), units, f"running control effort V(t) = {what}", "state")


def _model_member(mdl: _Model) -> Arg:
    if mdl.name == "cwh":
        return Arg("n", (), "rad/s", "mean motion of the target orbit", "state")
    return _vec("omega_t", "rad/s", "target's angular velocity (its body frame)", "state")


def _gen_params(mdl: _Model, method: str, margin: bool = False) -> dict:
    gp = dataclasses.asdict(mdl.cfg)
    if not margin:
        gp.pop("fire_margin")
    if method == "apf":
        for k in ("theta_min", "theta_max", "substeps", "handover_radius", "rank_tol"):
            gp.pop(k)
    if mdl.J is not None:
        gp["inertia"] = [[float(v) for v in mdl.J.row(i)] for i in range(3)]
    gp["runtime"] = (["state", "rate", "goal", "goal rate", "obstacle positions and rates", "control period"]
                     + (["P"] if method == "apf" else ["n or omega_t, T, theta0 (init)"]))
    return gp


def _rate(P: sp.Matrix, s: apf.ApfSymbols, explicit: sp.Expr, doc: str) -> tuple[list, sp.Matrix, sp.Symbol]:
    """Steps for grad phi and phi_dot (chaser, goal and obstacles moving, plus ``explicit``),
    phi = 1/2 eps' P eps + phi_r (5-1, 5-2).

    phi_r is written in the obstacle offsets d_i = x - x_i, named once: by the chain rule
    grad_x phi_r = sum_i dphi_r/dd_i and grad_(x_i) phi = -dphi_r/dd_i, so that
    phi_dot = grad_x phi_a . x' + grad_(x_f) phi_a . x_f' + sum_i dphi_r/dd_i . (x' - x_i').
    Every derivative is SymPy's; each obstacle's exponential is named once and shared by the
    gradient and the rate. The obstacles are taken one after the other (offset, exponential,
    then its terms added to running sums of the gradient and the rate), so that little is live
    across each call of exp."""
    eps = s.x - s.xf
    phi_a = sp.Rational(1, 2) * (eps.T * P * eps)[0]
    steps: list = []
    acc_g, acc_r = sp.zeros(3, 1), sp.Integer(0)
    for i, (o, od, N, psi, sig) in enumerate(zip(s.obs, s.obsd, s.Ns, s.psi, s.sigma)):
        d = sp.Matrix(sp.symbols(f"dobs{i}_0:3", real=True))
        q, g = sp.Symbol(f"qobs{i}", real=True), sp.Symbol(f"gauss{i}", real=True)
        quad = (d.T * N * d)[0]
        steps.append(let([(d[j], s.x[j] - o[j]) for j in range(3)] + [(q, quad)],
                         f"obstacle {i}: d = x - x_i, d' N d" if i == 0 else ""))
        steps.append(let([(g, sp.exp(-q / sig))], "its Gaussian exp(-(x - x_i)' N (x - x_i) / sigma)" if i == 0 else ""))
        dphi = apf.gradient(psi * sp.exp(-quad / sig), d).xreplace({sp.exp(-quad / sig): g})  # dphi_r / dd_i
        acc_g = acc_g + dphi
        acc_r = acc_r + sum(dphi[j] * (s.xd[j] - od[j]) for j in range(3))
        if i + 1 < len(s.obs):
            sg = sp.Matrix(sp.symbols(f"gacc{i}_0:3", real=True))
            sr = sp.Symbol(f"racc{i}", real=True)
            steps.append(let(list(zip(sg, acc_g)) + [(sr, acc_r)],
                             "running sums of grad phi_r and of its rate" if i == 0 else ""))
            acc_g, acc_r = sg, sr
    grad_a = apf.gradient(phi_a, s.x)
    grad = grad_a + acc_g
    rate = (grad_a.T * s.xd)[0] + (apf.gradient(phi_a, s.xf).T * s.xfd)[0] + explicit + acc_r
    gsyms = [sp.Symbol(f"grad_{i}_0", real=True) for i in range(3)]
    phidot = sp.Symbol("phidot", real=True)
    # one step, so that the common subexpressions of the gradient and the rate are shared
    steps.append(let(list(zip(gsyms, grad)) + [(phidot, rate)],
                     f"{doc}; phi_dot along the motion of chaser, goal and obstacles"))
    return steps, sp.Matrix(gsyms), phidot


def _fire(cond, doc: str):
    """The firing flag (1 or 0) of the test ``cond``."""
    fire = sp.Symbol("fire", real=True)
    return let([(fire, sp.Piecewise((1, cond), (0, True)))], doc), fire


def _margin_fire(mdl: _Model, phidot: sp.Symbol, grad: sp.Matrix, D: sp.Matrix, explicit_d: sp.Expr,
                 eq: str) -> tuple[list, sp.Symbol]:
    """The firing test with a margin (docs/departures.md B4a): phi_dot* = phi_dot + grad . D +
    ``explicit_d`` is the rate the commanded velocity x_d + D would give (phi_dot is affine in x_d,
    with coefficient grad phi; ``explicit_d`` is the change of the explicit term), and the step fires
    when phi_dot >= beta min(phi_dot*, 0), beta = fire_margin: whenever the dissertation's test
    fires, and also when the potential decreases at less than beta times the commanded rate."""
    beta = sp.Float(mdl.cfg.fire_margin)
    star = sp.Symbol("phidot_cmd", real=True)
    st = let([(star, phidot + sum(g * d for g, d in zip(grad, D)) + explicit_d)],
             "phi_dot* = phi_dot at the commanded velocity x_d + D")
    sf, fire = _fire(phidot >= beta * sp.Min(star, 0),
                     f"fire when phi_dot >= {mdl.cfg.fire_margin:g} min(phi_dot*, 0) ({eq} with a margin)")
    return [st, sf], fire


# -- APF ------------------------------------------------------------------------------------
def apf_kernels(model: str, cfg, inertia=None) -> list[Kernel]:
    mdl = _Model(model, cfg, inertia)
    members = ([] if model == "cwh" else [_model_member(mdl)]) + [_effort_member(mdl)]
    state = State(f"{model}_apf_state", f"APF guidance state ({model}): what persists between steps",
                  tuple(members))
    eff = state.matrix("effort")[0]
    x = _vec(mdl.q, mdl.qu, "current position" if model == "cwh" else "current relative attitude", "state")
    xd = _vec(mdl.v, mdl.vu, "current rate", "state")
    xf = _vec(f"{mdl.q}f", mdl.qu, "goal", "target")
    xfd = _vec(f"{mdl.v}f", mdl.vu, "goal rate", "target")
    P = Arg("P", (3, 3), "s^-2", "attractive weight (its symmetric part is used; positive definite)", "parameter")
    dt = Arg("dt", (), "s", "control period (> 0)", "time")
    obs_args = _obstacle_args(mdl)
    X, XD, XF, XFD = x.matrix(), xd.matrix(), xf.matrix(), xfd.matrix()
    steps: list = []
    if model == "saa":
        steps.append(Guard(dt.symbols()[0] > 0, "ERR_PERIOD", "dt > 0"))
    sp_, Ps = let_matrix("ps", _symmetric(P.matrix()), "symmetric part of P")
    steps.append(sp_)
    steps.append(Guard(sp.And(Ps[0, 0] > 0, Ps[:2, :2].det() > 0, Ps.det(method="berkowitz") > 0), "ERR_DOMAIN",
                       "P positive definite (leading minors)"))
    s = _apf_symbols(mdl, X, XD, XF, XFD, obs_args)
    # (5-1), (5-2)
    fsteps, grad, phidot = _rate(Ps, s, sp.Integer(0), "grad phi (by differentiation of 5-1, 5-2)")
    steps += fsteps
    sd, D = let_matrix("d", -s.k * grad - (XD - XFD), "desired change -k grad phi - (x_d - x_f_d) (5-3)")
    w = state.matrix("omega_t") if model == "saa" else None
    inputs = ([dt] if model == "saa" else []) + [x, xd, xf, xfd] + obs_args + [P]
    outputs = _outputs(mdl)
    where = "SAA attitude" if model == "saa" else "CWH translation"
    eqs = ("5-1", "5-2", "5-3", "docs/departures.md B5, B6 (bound on " + ("||dv||_2" if model == "cwh" else
                                                              "the torque over one period, per axis") + ")")

    def step_kernel(margin: bool) -> Kernel:
        if margin:
            fire_steps, fire = _margin_fire(mdl, phidot, grad, D, sp.Integer(0), "5-3")
            body = steps + [sd] + fire_steps
        else:
            fire_step, fire = _fire(phidot >= 0, "fire when phi_dot >= 0 (5-3)")
            body = steps + [fire_step, sd]
        imp_steps, outs, deff = _impulse(mdl, D, fire, dt.symbols()[0], w)
        return Kernel(
            name=f"{model}_apf{'_margin' if margin else ''}_step", family=f"guid_{model}",
            summary=(f"APF guidance step ({where}) with a firing margin: impulse when the potential decreases "
                     "at less than fire_margin times the commanded rate, bounded by the actuator." if margin else
                     f"APF guidance step ({where}): impulse when the potential grows, bounded by the actuator."),
            inputs=inputs, outputs=outputs, steps=body + imp_steps, results={a.name: outs[a.name] for a in outputs},
            equations=eqs + (("docs/departures.md B4a (firing margin)",) if margin else ()),
            generation_parameters=_gen_params(mdl, "apf", margin), state=state, state_reads=True,
            state_results={"effort": sp.Matrix([eff + deff])},
            notes=("obstacle heights, widths and shape, k" + (", fire_margin" if margin else "")
                   + " and the bound are fixed at generation",))
    init_inputs = [] if model == "cwh" else [_omega_arg("target's angular velocity")]
    res = {"effort": sp.Matrix([0])}
    if model == "saa":
        res["omega_t"] = init_inputs[0].matrix()
    init = Kernel(name=f"{model}_apf_init", family=f"guid_{model}", summary="Initialise the APF state.",
                  inputs=init_inputs, outputs=[], steps=[], results={}, equations=("5-3",),
                  generation_parameters={}, state=state, state_reads=False, state_results=res)
    return [init, step_kernel(False)] + ([step_kernel(True)] if cfg.fire_margin is not None else [])


# -- AAPF -----------------------------------------------------------------------------------
def _wm(tag: str, theta: sp.Matrix, eps: sp.Matrix) -> tuple:
    """W = Y + Z (the Jacobian of d/dt(R'R) eps in theta_dot) and W' = Q U by modified
    Gram-Schmidt (Q 6x3 orthonormal, U 3x3 upper triangular, and the reciprocals of U's
    diagonal): W W' = U'U is never formed, so the pseudo-inverse of (6-3) costs cond(W), not
    cond(W)^2, in rounding."""
    td = sp.Matrix(sp.symbols("thd_0:6", real=True))
    sw, W = let_matrix(f"{tag}w", apf.linear_parameterisation(theta, td, eps), "Y + Z")
    steps = [sw]
    cols = [W[i, :].T for i in range(3)]
    q, U, Uinv = [], {}, {}
    for j in range(3):
        a = cols[j]
        for i in range(j):
            u = sp.Symbol(f"{tag}u{i}{j}", real=True)
            steps.append(let([(u, (q[i].T * a)[0])]))
            U[i, j] = u
            st, a = let_matrix(f"{tag}a{j}{i}", a - u * q[i])
            steps.append(st)
        u, ui = sp.Symbol(f"{tag}u{j}{j}", real=True), sp.Symbol(f"{tag}ui{j}", real=True)
        steps.append(let([(u, sp.sqrt(sum(v**2 for v in a)))], "modified Gram-Schmidt on the rows of Y + Z"
                         if j == 0 else ""))
        steps.append(let([(ui, 1 / u)]))
        U[j, j] = u
        Uinv[j] = ui
        st, qj = let_matrix(f"{tag}q{j}", a * ui)
        steps.append(st)
        q.append(qj)
    return steps, W, q, U, Uinv


def _theta_dot(tag: str, wm, theta, x, xd, xf, xfd, Kd, Kf) -> tuple[list, sp.Matrix]:
    """Update law (6-3): theta_dot = -(Y+Z)^# [Kd x_d + Kf x_f_d + R'R (x_d - x_f_d) + e],
    (Y+Z)^# = W'(W W')^-1 = Q U'^-1: forward substitution, then a combination of the q_i."""
    _, W, q, U, Uinv = wm
    eps = x - xf
    e = apf.adaptive_error(Kd * x + Kf * xf, theta, eps)  # (6-2)
    R = apf.cholesky_factor(theta)
    rhs = Kd * xd + Kf * xfd + R.T * R * (xd - xfd) + e
    sr, rhs = let_matrix(f"{tag}rhs", rhs, "bracket of (6-3)")
    y = []
    steps = [sr]
    for j in range(3):
        yj = sp.Symbol(f"{tag}y{j}", real=True)
        steps.append(let([(yj, (rhs[j] - sum(U[i, j] * y[i] for i in range(j))) * Uinv[j])],
                         "U' y = [...]" if j == 0 else ""))
        y.append(yj)
    st, thd = let_matrix(f"{tag}thd", -(q[0] * y[0] + q[1] * y[1] + q[2] * y[2]), "theta_dot (6-3)")
    return steps + [st], thd


def _clip(v: sp.Expr, lo: float, hi: float) -> sp.Expr:
    return sp.Max(sp.Min(v, sp.Float(hi)), sp.Float(lo))


def _expm_steps(name: str, A: sp.Matrix, tcoef: sp.Expr) -> tuple[list, sp.Matrix]:
    """expm(A t) at a fixed cost: scale by 2^-s, Taylor polynomial (Horner), square s times."""
    steps = []
    sm, M = let_matrix(f"{name}s", A * tcoef / 2**EXPM_SQUARINGS, f"A T / 2^{EXPM_SQUARINGS}")
    steps.append(sm)
    n = A.rows
    E = sp.eye(n)
    for k in range(EXPM_DEGREE, 0, -1):  # I + M/1 (I + M/2 (... (I + M/q)))
        st, E = let_matrix(f"{name}h{k}", sp.eye(n) + M * E / k, "Taylor (Horner)" if k == EXPM_DEGREE else "")
        steps.append(st)
    for j in range(EXPM_SQUARINGS):
        st, E = let_matrix(f"{name}q{j}", E * E, "squarings" if j == 0 else "")
        steps.append(st)
    return steps, E


def _profile_gains(mdl: _Model, p: sp.Matrix, Ts: sp.Symbol, tol: float) -> tuple[list, sp.Matrix, sp.Matrix]:
    """Kd = -Phi12(T)^-1 Phi11(T) = Phi22(-T) Phi12(-T)^-1 and Kf = Phi12(T)^-1 of (6-1)."""
    model = mdl.name
    A21, A22 = mdl.blocks(p)
    if model == "cwh":
        phi = cwh.stm(p[0], Ts)  # closed form of expm(A T), derived
        isteps: list = []
    else:
        A = sp.Matrix(sp.BlockMatrix([[sp.zeros(3), sp.eye(3)], [A21, A22]]))
        sa, A = let_matrix("a", A, "coast matrix [[0, I], [A21(omega_t), A22(omega_t)]] (A-12, compensated)")
        na = sp.Symbol("a_norm1", real=True)
        colsum = [sum(sp.Abs(A[i, j]) for i in range(6)) for j in range(6)]
        isteps = [sa, let([(na, sp.Max(*colsum) * Ts)], "||A T||_1"),
                  Guard(na <= sp.Float(EXPM_LIMIT), "ERR_DOMAIN", f"||A T||_1 <= {EXPM_LIMIT:g}")]
        es, phi = _expm_steps("ex", A, Ts)
        isteps += es
    sph, phi = let_matrix("phiT", phi[:3, :], "Phi11(T), Phi12(T)")
    inv_steps, Kf = conditioned_inverse("p12inv", phi[:3, 3:], tol, "Phi12(T)")
    Kd = -Kf * phi[:3, :3]
    return isteps + [sph] + inv_steps, Kd, Kf


def aapf_kernels(model: str, cfg, tol: float, inertia=None) -> list[Kernel]:
    mdl = _Model(model, cfg, inertia)
    c = cfg
    members = (_model_member(mdl),
               Arg("Kd", (3, 3), "s^-1", "velocity-profile gain on the position: -Phi12(T)^-1 Phi11(T)", "state"),
               Arg("Kf", (3, 3), "s^-1", "velocity-profile gain on the goal: Phi12(T)^-1", "state"),
               Arg("theta", (6,), "s^-1", "adaptive estimates [rho11 rho12 rho13 rho22 rho23 rho33], R'R = P", "state"),
               _effort_member(mdl))
    state = State(f"{model}_aapf_state", f"AAPF guidance state ({model}): model parameter, velocity-profile "
                  "gains and adaptive estimates", members)
    gp = _gen_params(mdl, "aapf")
    lo, hi = c.theta_min, c.theta_max

    # init: the velocity profile q_d = Kd q + Kf q_f of (6-1) for the transfer time T
    nlo, nhi = envelope.MEAN_MOTION
    p_arg = (Arg("n", (), "rad/s", f"mean motion of the target orbit, {nlo:g} to {nhi:g}", "parameter",
                 bound=(nlo, nhi)) if model == "cwh"
             else _omega_arg("target's angular velocity (its body frame)"))
    T = _horizon_arg()
    th0 = Arg("theta0", (6,), "s^-1", "initial estimates, inside [theta_min, theta_max]", "state",
              bound=(float(min(lo)), float(max(hi))))
    Ts = T.symbols()[0]
    p = p_arg.matrix()
    guards = []
    inside = sp.And(*[sp.And(v >= sp.Float(a), v <= sp.Float(b)) for v, a, b in zip(th0.symbols(), lo, hi)])
    guards.append(Guard(inside, "ERR_DOMAIN", "theta_min <= theta0 <= theta_max"))
    gsteps, Kd, Kf = _profile_gains(mdl, p, Ts, tol)
    init = Kernel(
        name=f"{model}_aapf_init", family=f"guid_{model}",
        summary="Initialise the AAPF state: velocity-profile gains for the transfer time T, estimates theta0.",
        inputs=[p_arg, T, th0], outputs=[], steps=guards + gsteps, results={},
        equations=("6-1", "B-6", "Phi22(-T) Phi12(-T)^-1 = -Phi12(T)^-1 Phi11(T)"),
        generation_parameters=gp, state=state, state_reads=False,
        state_results={p_arg.name: p, "Kd": _flat(Kd), "Kf": _flat(Kf), "theta": th0.matrix(),
                       "effort": sp.Matrix([0])},
        notes=(("Phi(T) by scaling and squaring: omega_t is a runtime value, so the STM has no "
                "generation-time modal form here") if model == "saa" else "Phi(T) is the CWH closed form",))

    # a new horizon for the velocity profile (e.g. the time to go), estimates kept
    pm = state.matrix(_model_member(mdl).name)
    hsteps, hKd, hKf = _profile_gains(mdl, pm, Ts, tol)
    horizon = Kernel(
        name=f"{model}_aapf_horizon", family=f"guid_{model}",
        summary="Set the transfer time T of the AAPF velocity profile (Kd, Kf), keeping the estimates.",
        inputs=[T], outputs=[], steps=hsteps, results={},
        equations=("6-1", "B-6"), generation_parameters=gp, state=state, state_reads=True,
        # the state read is n or omega_t, written by init within its bounds; any other value
        # fails the ||A T||_1 guard or gives a bounded, guarded Phi12^-1: no overflow test
        result_check=False,
        state_results={"Kd": _flat(hKd), "Kf": _flat(hKf)},
        notes=("the update law (6-3) treats Kd and Kf as constants: call this between steps to shrink the "
               "horizon (a time-to-go reading of 6-1), not to follow it continuously",))

    # step
    x = _vec(mdl.q, mdl.qu, "current position" if model == "cwh" else "current relative attitude", "state")
    xd = _vec(mdl.v, mdl.vu, "current rate", "state")
    xf = _vec(f"{mdl.q}f", mdl.qu, "goal", "target")
    xfd = _vec(f"{mdl.v}f", mdl.vu, "goal rate (constant over the period)", "target")
    dt = Arg("dt", (), "s", "control period (> 0)", "time")
    obs_args = _obstacle_args(mdl)
    X, XD, XF, XFD = x.matrix(), xd.matrix(), xf.matrix(), xfd.matrix()
    th = state.matrix("theta")
    sKd, sKf = state.matrix("Kd"), state.matrix("Kf")
    Kd_m = sp.Matrix(3, 3, list(sKd))
    Kf_m = sp.Matrix(3, 3, list(sKf))
    pm = state.matrix(_model_member(mdl).name)
    dts = dt.symbols()[0]
    steps: list = [Guard(dts > 0, "ERR_PERIOD", "dt > 0")]
    eps = X - XF
    wm0 = _wm("c", th, eps)
    steps += wm0[0]
    e2 = sp.Symbol("eps2", real=True)
    U0 = wm0[3]
    tr, det0 = sp.Symbol("mtr", real=True), sp.Symbol("mdet", real=True)
    steps.append(let([(e2, sum(v**2 for v in eps)), (tr, sum(v**2 for v in wm0[1]) / 3),
                      (det0, (U0[0, 0] * U0[1, 1] * U0[2, 2])**2)],
                     "||eps||^2; trace(M)/3 and det(M) of M = (Y+Z)(Y+Z)' = U'U"))
    steps.append(Guard(sp.And(e2 > sp.Float(c.handover_radius**2), det0 > sp.Float(c.rank_tol) * tr**3), "HANDOVER",
                       "outside the hand-over region: ||eps|| > radius and (Y+Z) of full rank"))
    st0, td0 = _theta_dot("c", wm0, th, X, XD, XF, XFD, Kd_m, Kf_m)
    steps += st0
    # the firing potential: phi_a(theta) + k phi_r, whose negative gradient the law (6-5) commands
    R = apf.cholesky_factor(th)
    sP, Pa = let_matrix("pa", R.T * R, "P = R'R")
    steps.append(sP)
    s = _apf_symbols(mdl, X, XD, XF, XFD, obs_args, psi_scale=c.k)
    W0 = wm0[1]
    # d phi_a / dt = 1/2 eps' (Y+Z) theta_dot: the explicit time dependence through theta
    fsteps, grad, phidot = _rate(Pa, s, (eps.T * W0 * td0)[0] / 2, "grad (phi_a + k phi_r)")
    steps += fsteps
    sd, D = let_matrix("d", -grad - (XD - XFD), "desired change -R'R eps - k grad phi_r - (x_d - x_f_d) (6-5)")
    eff = state.matrix("effort")[0]
    outputs = _outputs(mdl)
    inputs = [dt, x, xd, xf, xfd] + obs_args
    where = "CWH translation" if model == "cwh" else "SAA attitude"

    def step_kernel(margin: bool) -> Kernel:
        if margin:
            # theta_dot (6-3) is affine in x_d: the bracket grows by (Kd + R'R) D, and (Y+Z)(Y+Z)^# = I,
            # so the explicit term 1/2 eps' (Y+Z) theta_dot changes by -1/2 eps' (Kd + R'R) D
            fire_steps, fire = _margin_fire(mdl, phidot, grad, D, -(eps.T * (Kd_m + Pa) * D)[0] / 2, "6-5")
            body = steps + [sd] + fire_steps
        else:
            fire_step, fire = _fire(phidot >= 0, "fire when phi_dot >= 0 (6-5)")
            body = steps + [fire_step, sd]
        imp_steps, outs, deff = _impulse(mdl, D, fire, dts, pm if model == "saa" else None)
        rk_steps, theta_next = _coast_estimates(mdl, c, pm, X, XD, XF, XFD, outs["dv" if model == "cwh" else "dw"],
                                                th, Kd_m, Kf_m, dts, lo, hi)
        return Kernel(
            name=f"{model}_aapf{'_margin' if margin else ''}_step", family=f"guid_{model}",
            summary=(f"AAPF guidance step ({where}) with a firing margin: adaptive attractive weight tracking the "
                     "TPBVP velocity profile, impulse when the potential decreases at less than fire_margin times "
                     "the commanded rate." if margin else
                     f"AAPF guidance step ({where}): adaptive attractive weight tracking the TPBVP velocity profile."),
            inputs=inputs, outputs=outputs, steps=body + imp_steps + rk_steps,
            results={a.name: outs[a.name] for a in outputs},
            equations=("6-1", "6-2", "6-3", "6-4 (box projection after each RK4 step)", "6-5",
                       "docs/departures.md B4 (firing test on phi_a + k phi_r)")
            + (("docs/departures.md B4a (firing margin)",) if margin else ()),
            generation_parameters=_gen_params(mdl, "aapf", margin), state=state, state_reads=True,
            state_results={"theta": theta_next, "effort": sp.Matrix([eff + deff])},
            notes=(f"theta is carried to the next instant by {c.substeps} RK4 steps over the predicted coast, "
                   "each followed by the projection",
                   "APO_HANDOVER near the goal: continue with the APF " + ("margin " if margin else "")
                   + "step and P = R'R / k (frozen estimates)"))

    return [init, horizon, step_kernel(False)] + ([step_kernel(True)] if c.fire_margin is not None else [])


def _coast_estimates(mdl: _Model, c, pm, X, XD, XF, XFD, dvec, th, Kd_m, Kf_m, dts, lo, hi) -> tuple[list, sp.Matrix]:
    """The estimates over the period: RK4 on (q, q_d, theta) along the predicted coast from the
    velocity after the impulse, each RK4 step followed by the projection (6-4)."""
    steps: list = []
    A21, A22 = mdl.blocks(pm)
    sA, A21 = let_matrix("a21", A21, "coast q_dd = A21 q + A22 q_d")
    sB, A22 = let_matrix("a22", A22)
    steps += [sA, sB]
    h = sp.Symbol("h", real=True)
    steps.append(let([(h, dts / c.substeps)], "RK4 step"))
    z_q, z_v, z_t = X, XD + dvec, th

    def f(tag, q, v, t, s_off):
        wm = _wm(tag, t, q - (XF + XFD * s_off))
        st, thd = _theta_dot(tag, wm, t, q, v, XF + XFD * s_off, XFD, Kd_m, Kf_m)
        return wm[0] + st, v, A21 * q + A22 * v, thd

    for j in range(c.substeps):
        s0 = j * h
        ks = []
        q, v, t = z_q, z_v, z_t
        for stage, (frac, wgt) in enumerate(((0, 1), (sp.Rational(1, 2), 2), (sp.Rational(1, 2), 2), (1, 1))):
            if stage > 0:
                kq, kv, kt = ks[-1]
                sq, q = let_matrix(f"k{j}{stage}q", z_q + frac * h * kq)
                sv, v = let_matrix(f"k{j}{stage}v", z_v + frac * h * kv)
                stt, t = let_matrix(f"k{j}{stage}t", z_t + frac * h * kt)
                steps += [sq, sv, stt]
            fs, kq, kv, kt = f(f"k{j}{stage}", q, v, t, s0 + frac * h)
            steps += fs
            ks.append((kq, kv, kt))
        comb = [sum((w * k[i] for w, k in zip((1, 2, 2, 1), ks)), sp.zeros(3 if i < 2 else 6, 1)) for i in range(3)]
        sq, z_q = let_matrix(f"z{j}q", z_q + h / 6 * comb[0], f"RK4 step {j + 1} of {c.substeps}")
        sv, z_v = let_matrix(f"z{j}v", z_v + h / 6 * comb[1])
        stt, z_t = let_matrix(f"z{j}t", z_t + h / 6 * comb[2],
                              "theta, then the projection (6-4) on [theta_min, theta_max]")
        scl, z_t = let_matrix(f"z{j}p", sp.Matrix([_clip(z_t[i], lo[i], hi[i]) for i in range(6)]))
        steps += [sq, sv, stt, scl]
    return steps, z_t
