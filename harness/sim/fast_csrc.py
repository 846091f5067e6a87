"""The C source of the fast plant (``apogen.harness.sim.fast_plant``) and its cffi build.

The source is assembled here from three parts:

* the zonal gravity J2..J6, derived with SymPy as the gradient of the zonal potential
  ``U = mu/r [1 - sum_n J_n (R/r)^n P_n(z/r)]`` (pole = z) and printed as C after common
  subexpression elimination (``zonal_c``); mu, R and J2..J6 stay arguments, so any configured
  constants are served by the same code (J_n = 0 above the configured degree);
* the DOP853 tableau and error estimators, printed from scipy's own coefficient tables
  (``scipy.integrate._ivp.dop853_coefficients``) with ``repr`` (exact doubles), and the step-size
  control of scipy's DOP853 (same safety factor, limits and error norm);
* a hand-written template: the environment of ``apogen.harness.sim.environment`` term by term
  (faceted drag with Vallado's exponential atmosphere on WGS84 geodetic altitude, solar pressure
  with the cylindrical shadow, Sun and Moon third-body terms in the difference form from
  ephemerides interpolated between brahe evaluations, gravity gradient), the rigid-body
  derivative, the eigenaxis hold, the wheels, the thrusters' lag as the exact exponential
  between switches, and the least distance between two bodies inside every integrator step
  (``watch_step``, for ``Plant.watch_distances``).

The build is cached in the user's cache by a digest of the source, the compiler flags and the
Python version (``build``); SymPy runs only when the cache misses (about a second).
"""
from __future__ import annotations

import hashlib
import sys
from functools import lru_cache
from pathlib import Path

from apogen.harness.build.library import cached_extension
from apogen.paths import cache_dir

#: bumped whenever the template below changes meaning (part of the cache key with the template)
VERSION = "fastplant-2"

CDEF = r"""
typedef struct {
    double mu, re, j[5];
    double mu_sun, mu_moon, omega_e, p_srp, au;
    int srp_inv_sq, drag, srp, sun, moon, gg, aero_torque, solar_torque, geodetic;
    double cd[6], cr[6], rel[18];
    int n_atm;
    double h0[64], rho0[64], H[64];
    double wgs_a, wgs_f;
    double mass, side, J[9], Ji[9];
    double eph_t0, eph_h, sun3[9], moon3[9];
    int has_obs, ideal;
    double qref[4], keig, ceig, Jh[9];
    double fw_I, fw_cc, fw_cv, fw_amax, fw_smax, fw_width, fw_scale[3];
    int fw_ff;
    double t_seg, lam, Fc[3], Fd[3];
    long nfev;
    int n_watch, watch_a[2], watch_b[2];
    double watch_min[2], watch_t[2];
} fp_params;

void fp_env(const fp_params *p, double t, const double *y13, double *out);
void fp_rhs(fp_params *p, double t, const double *y, double *dy);
void fp_zonal(const double *r, double mu, double re, const double *j, double *a);
double fp_altitude(const fp_params *p, const double *r);
double fp_shadow(const double *r, const double *rsun, double re);
void fp_ephem(const fp_params *p, double t, double *rsun, double *rmoon);
int fp_integrate(fp_params *p, double t0, double t1, double *y, int n, const double *atol,
                 double rtol, double deadline, long max_steps, double *h_io, long *nsteps);
"""

_TEMPLATE = r"""
#include <math.h>
#include <string.h>
#include <time.h>

__CDEF__

/* ---- zonal gravity (SymPy gradient of the zonal potential) ------------------------------ */
void fp_zonal(const double *r, double mu, double re, const double *j, double *a)
{
    const double x = r[0], y = r[1], z = r[2];
    const double J2 = j[0], J3 = j[1], J4 = j[2], J5 = j[3], J6 = j[4];
__ZONAL__
}

/* ---- WGS84 geodetic altitude (Bowring-type fixed point, to convergence) ------------------- */
double fp_altitude(const fp_params *p, const double *r)
{
    const double x = r[0], y = r[1], z = r[2];
    if (!p->geodetic) return sqrt(x * x + y * y + z * z) - p->re;
    const double a = p->wgs_a, f = p->wgs_f, e2 = f * (2.0 - f);
    const double rho = sqrt(x * x + y * y);
    double lat = atan2(z, rho * (1.0 - e2)), N = a, h = 0.0;
    for (int k = 0; k < 30; ++k) {
        const double s = sin(lat), c = cos(lat);
        N = a / sqrt(1.0 - e2 * s * s);
        h = rho * c + z * s - a * a / N;
        const double lat2 = atan2(z, rho * (1.0 - e2 * N / (N + h)));
        if (fabs(lat2 - lat) < 1e-15) { lat = lat2; break; }
        lat = lat2;
    }
    {
        const double s = sin(lat), c = cos(lat);
        N = a / sqrt(1.0 - e2 * s * s);
        h = rho * c + z * s - a * a / N;
    }
    return h;
}

/* ---- cylindrical shadow: 0 behind the Earth inside the cylinder of radius re, else 1 ------ */
double fp_shadow(const double *r, const double *rs, double re)
{
    const double sn = sqrt(rs[0] * rs[0] + rs[1] * rs[1] + rs[2] * rs[2]);
    const double ex = rs[0] / sn, ey = rs[1] / sn, ez = rs[2] / sn;
    const double pr = r[0] * ex + r[1] * ey + r[2] * ez;
    const double dx = r[0] - pr * ex, dy = r[1] - pr * ey, dz = r[2] - pr * ez;
    if (pr >= 1.0 || sqrt(dx * dx + dy * dy + dz * dz) > re) return 1.0;
    return 0.0;
}

/* ---- Sun and Moon: quadratic through brahe's positions at eph_t0, +h, +2h ---------------- */
void fp_ephem(const fp_params *p, double t, double *rs, double *rm)
{
    const double s = (t - p->eph_t0) / p->eph_h;            /* 0, 1, 2 at the nodes */
    const double l0 = 0.5 * (s - 1.0) * (s - 2.0), l1 = -s * (s - 2.0), l2 = 0.5 * s * (s - 1.0);
    for (int i = 0; i < 3; ++i) {
        rs[i] = l0 * p->sun3[i] + l1 * p->sun3[3 + i] + l2 * p->sun3[6 + i];
        rm[i] = l0 * p->moon3[i] + l1 * p->moon3[3 + i] + l2 * p->moon3[6 + i];
    }
}

static void point_mass(const double *r, const double *rb, double gm, double *a)
{
    const double dx = r[0] - rb[0], dy = r[1] - rb[1], dz = r[2] - rb[2];
    const double d3 = pow(dx * dx + dy * dy + dz * dz, 1.5);
    const double b3 = pow(rb[0] * rb[0] + rb[1] * rb[1] + rb[2] * rb[2], 1.5);
    a[0] = -gm * (dx / d3 + rb[0] / b3);
    a[1] = -gm * (dy / d3 + rb[1] / b3);
    a[2] = -gm * (dz / d3 + rb[2] / b3);
}

static void facets(const fp_params *p, const double *u, double k, const double *coef, int want_torque,
                   double *F, double *tau)
{
    const double area = p->side * p->side, half = 0.5 * p->side;
    double w_sum = 0.0, mx = 0.0, my = 0.0, mz = 0.0;
    for (int axis = 0; axis < 3; ++axis) {
        const double c = u[axis];
        if (c == 0.0) continue;
        const int i = c > 0.0 ? 2 * axis : 2 * axis + 1;
        const double w = area * coef[i] * fabs(c);
        w_sum += w;
        if (want_torque) {
            double o[3] = {p->rel[3 * i], p->rel[3 * i + 1], p->rel[3 * i + 2]};
            o[axis] += c > 0.0 ? half : -half;
            mx += w * o[0]; my += w * o[1]; mz += w * o[2];
        }
    }
    const double s = -k * w_sum;
    F[0] = s * u[0]; F[1] = s * u[1]; F[2] = s * u[2];
    if (!want_torque) { tau[0] = tau[1] = tau[2] = 0.0; return; }
    const double kx = -k * u[0], ky = -k * u[1], kz = -k * u[2];
    tau[0] = my * kz - mz * ky; tau[1] = mz * kx - mx * kz; tau[2] = mx * ky - my * kx;
}

/* Environment at (t, y13): out[0..2] gravity (two-body + zonal), [3..5] Sun, [6..8] Moon,
   [9..11] drag force/m in ECI, [12..14] SRP force/m in ECI, [15..17] gg torque, [18..20]
   aero torque, [21..23] solar torque, [24] rho, [25] altitude, [26] illumination;
   [27..29] body surface force (N), [30..32] total torque (N m), [33..41] C (row-major). */
void fp_env(const fp_params *p, double t, const double *y, double *out)
{
    memset(out, 0, 42 * sizeof(double));
    const double rx = y[0], ry = y[1], rz = y[2], vx = y[3], vy = y[4], vz = y[5];
    double e1 = y[6], e2 = y[7], e3 = y[8], et = y[9];
    const double sq = 1.0 / sqrt(e1 * e1 + e2 * e2 + e3 * e3 + et * et);
    e1 *= sq; e2 *= sq; e3 *= sq; et *= sq;
    const double d = et * et - e1 * e1 - e2 * e2 - e3 * e3;
    const double C[9] = {d + 2 * e1 * e1, 2 * (e1 * e2 + et * e3), 2 * (e1 * e3 - et * e2),
                         2 * (e2 * e1 - et * e3), d + 2 * e2 * e2, 2 * (e2 * e3 + et * e1),
                         2 * (e3 * e1 + et * e2), 2 * (e3 * e2 - et * e1), d + 2 * e3 * e3};
    memcpy(out + 33, C, sizeof C);
    fp_zonal(y, p->mu, p->re, p->j, out);
    double rs[3], rm[3];
    if (p->sun || p->srp || p->moon) fp_ephem(p, t, rs, rm);
    if (p->sun) point_mass(y, rs, p->mu_sun, out + 3);
    if (p->moon) point_mass(y, rm, p->mu_moon, out + 6);
    double Fb[3] = {0, 0, 0}, tq[3] = {0, 0, 0}, F[3], tau[3];
    const double im = 1.0 / p->mass;
    out[26] = NAN; out[25] = NAN;
    if (p->drag) {
        const double we = p->omega_e;
        const double wx = vx + we * ry, wy = vy - we * rx, wz = vz;
        const double vb[3] = {C[0] * wx + C[1] * wy + C[2] * wz, C[3] * wx + C[4] * wy + C[5] * wz,
                              C[6] * wx + C[7] * wy + C[8] * wz};
        const double vn = sqrt(vb[0] * vb[0] + vb[1] * vb[1] + vb[2] * vb[2]);
        const double h = fp_altitude(p, y);
        int i = 0;
        while (i + 1 < p->n_atm && p->h0[i + 1] <= h) ++i;
        const double rho = p->rho0[i] * exp(-(h - p->h0[i]) / p->H[i]);
        F[0] = F[1] = F[2] = tau[0] = tau[1] = tau[2] = 0.0;
        if (vn > 0.0) {
            const double u[3] = {vb[0] / vn, vb[1] / vn, vb[2] / vn};
            facets(p, u, 0.5 * rho * vn * vn, p->cd, p->aero_torque, F, tau);
        }
        for (int k = 0; k < 3; ++k) {
            Fb[k] += F[k]; tq[k] += tau[k]; out[18 + k] = tau[k];
            out[9 + k] = im * (C[k] * F[0] + C[3 + k] * F[1] + C[6 + k] * F[2]);
        }
        out[24] = rho; out[25] = h;
    }
    if (p->srp) {
        const double nu = fp_shadow(y, rs, p->re);
        F[0] = F[1] = F[2] = tau[0] = tau[1] = tau[2] = 0.0;
        if (nu > 0.0) {
            double dx = rs[0] - rx, dy = rs[1] - ry, dz = rs[2] - rz;
            const double dn = sqrt(dx * dx + dy * dy + dz * dz);
            double pp = p->p_srp * nu;
            if (p->srp_inv_sq) pp *= (p->au / dn) * (p->au / dn);
            dx /= dn; dy /= dn; dz /= dn;
            const double sb[3] = {C[0] * dx + C[1] * dy + C[2] * dz, C[3] * dx + C[4] * dy + C[5] * dz,
                                  C[6] * dx + C[7] * dy + C[8] * dz};
            facets(p, sb, pp, p->cr, p->solar_torque, F, tau);
        }
        for (int k = 0; k < 3; ++k) {
            Fb[k] += F[k]; tq[k] += tau[k]; out[21 + k] = tau[k];
            out[12 + k] = im * (C[k] * F[0] + C[3 + k] * F[1] + C[6 + k] * F[2]);
        }
        out[26] = nu;
    }
    if (p->gg) {
        const double rb[3] = {C[0] * rx + C[1] * ry + C[2] * rz, C[3] * rx + C[4] * ry + C[5] * rz,
                              C[6] * rx + C[7] * ry + C[8] * rz};
        const double *J = p->J;
        const double jx = J[0] * rb[0] + J[1] * rb[1] + J[2] * rb[2];
        const double jy = J[3] * rb[0] + J[4] * rb[1] + J[5] * rb[2];
        const double jz = J[6] * rb[0] + J[7] * rb[1] + J[8] * rb[2];
        const double r2 = rb[0] * rb[0] + rb[1] * rb[1] + rb[2] * rb[2];
        const double g = 3.0 * p->mu / (r2 * r2 * sqrt(r2));
        out[15] = g * (rb[1] * jz - rb[2] * jy);
        out[16] = g * (rb[2] * jx - rb[0] * jz);
        out[17] = g * (rb[0] * jy - rb[1] * jx);
        for (int k = 0; k < 3; ++k) tq[k] += out[15 + k];
    }
    memcpy(out + 27, Fb, sizeof Fb);
    memcpy(out + 30, tq, sizeof tq);
}

/* rigid-body derivative of y13 with body control force fc (N) and torque uc (N m) */
static void body_rhs(const fp_params *p, double t, const double *y, const double *fc, const double *uc,
                     double *dy, double *wtmp)
{
    fp_env(p, t, y, wtmp);
    const double *C = wtmp + 33;
    double fb[3], tq[3];
    for (int k = 0; k < 3; ++k) { fb[k] = wtmp[27 + k] + fc[k]; tq[k] = wtmp[30 + k] + uc[k]; }
    const double im = 1.0 / p->mass;
    double a[3];
    for (int k = 0; k < 3; ++k)
        a[k] = wtmp[k] + wtmp[3 + k] + wtmp[6 + k] + im * (C[k] * fb[0] + C[3 + k] * fb[1] + C[6 + k] * fb[2]);
    const double wx = y[10], wy = y[11], wz = y[12];
    const double *J = p->J, *Ji = p->Ji;
    const double hx = J[0] * wx + J[1] * wy + J[2] * wz;
    const double hy = J[3] * wx + J[4] * wy + J[5] * wz;
    const double hz = J[6] * wx + J[7] * wy + J[8] * wz;
    const double bx = tq[0] - (wy * hz - wz * hy), by = tq[1] - (wz * hx - wx * hz), bz = tq[2] - (wx * hy - wy * hx);
    const double e1 = y[6], e2 = y[7], e3 = y[8], et = y[9];
    dy[0] = y[3]; dy[1] = y[4]; dy[2] = y[5];
    dy[3] = a[0]; dy[4] = a[1]; dy[5] = a[2];
    dy[6] = 0.5 * (et * wx + e2 * wz - e3 * wy);
    dy[7] = 0.5 * (et * wy + e3 * wx - e1 * wz);
    dy[8] = 0.5 * (et * wz + e1 * wy - e2 * wx);
    dy[9] = -0.5 * (e1 * wx + e2 * wy + e3 * wz);
    dy[10] = Ji[0] * bx + Ji[1] * by + Ji[2] * bz;
    dy[11] = Ji[3] * bx + Ji[4] * by + Ji[5] * bz;
    dy[12] = Ji[6] * bx + Ji[7] * by + Ji[8] * bz;
}

static void eigenaxis(const fp_params *p, const double *q, const double *w, double *tc)
{
    const double e1 = q[0], e2 = q[1], e3 = q[2], et = q[3];
    const double r1 = p->qref[0], r2 = p->qref[1], r3 = p->qref[2], rt = p->qref[3];
    double a1 = rt * e1 - et * r1 + (e2 * r3 - e3 * r2);
    double a2 = rt * e2 - et * r2 + (e3 * r1 - e1 * r3);
    double a3 = rt * e3 - et * r3 + (e1 * r2 - e2 * r1);
    if (et * rt + e1 * r1 + e2 * r2 + e3 * r3 < 0.0) { a1 = -a1; a2 = -a2; a3 = -a3; }
    const double wx = w[0], wy = w[1], wz = w[2];
    const double *J = p->Jh; /* the inertia the attitude hold assumes (the body's unless dispersed) */
    const double hx = J[0] * wx + J[1] * wy + J[2] * wz;
    const double hy = J[3] * wx + J[4] * wy + J[5] * wz;
    const double hz = J[6] * wx + J[7] * wy + J[8] * wz;
    const double ux = -p->keig * a1 - p->ceig * wx, uy = -p->keig * a2 - p->ceig * wy,
                 uz = -p->keig * a3 - p->ceig * wz;
    tc[0] = J[0] * ux + J[1] * uy + J[2] * uz + (wy * hz - wz * hy);
    tc[1] = J[3] * ux + J[4] * uy + J[5] * uz + (wz * hx - wx * hz);
    tc[2] = J[6] * ux + J[7] * uy + J[8] * uz + (wx * hy - wy * hx);
}

/* wheels: dOmega/dt and the torque on the body; the speed limit is a clamp on the derivative
   (an outward acceleration at or beyond the limit is zero), no event */
static void wheels(const fp_params *p, const double *Om, const double *tc, const double *w, double *dOm, double *tb)
{
    const double I = p->fw_I;
    const double h[3] = {I * Om[0], I * Om[1], I * Om[2]};
    const double g[3] = {w[1] * h[2] - w[2] * h[1], w[2] * h[0] - w[0] * h[2], w[0] * h[1] - w[1] * h[0]};
    if (p->ideal) {
        for (int k = 0; k < 3; ++k) { dOm[k] = (-tc[k] - g[k]) / I; tb[k] = tc[k]; }
        return;
    }
    for (int k = 0; k < 3; ++k) {
        const double s = p->fw_width > 0.0 ? tanh(Om[k] / p->fw_width) : (Om[k] > 0.0 ? 1.0 : (Om[k] < 0.0 ? -1.0 : 0.0));
        const double tf = p->fw_scale[k] * (p->fw_cc * s + p->fw_cv * Om[k]);
        double tm = -tc[k] - g[k];                      /* gyroscopic feed-forward */
        if (p->fw_ff) tm += tf;
        double acc = (tm - tf) / I;
        if (acc > p->fw_amax) acc = p->fw_amax;
        if (acc < -p->fw_amax) acc = -p->fw_amax;
        if (Om[k] >= p->fw_smax && acc > 0.0) acc = 0.0;
        if (Om[k] <= -p->fw_smax && acc < 0.0) acc = 0.0;
        dOm[k] = acc;
        tb[k] = -I * acc - g[k];
    }
}

/* reduced state: target (13, absolute), chaser (13, ECI differences from the target for r, v),
   [obstacle (13, likewise)], wheels (3). Thrust: body force Fc + Fd exp(-lam (t - t_seg)). */
void fp_rhs(fp_params *p, double t, const double *y, double *dy)
{
    double w[42], yc[13], dc[13], tc[3], tb[3], dOm[3], F[3];
    const double zero[3] = {0.0, 0.0, 0.0};
    p->nfev++;
    body_rhs(p, t, y, zero, zero, dy, w);
    const int iw = p->has_obs ? 39 : 26;
    memcpy(yc, y + 13, sizeof yc);
    for (int k = 0; k < 6; ++k) yc[k] += y[k];
    if (p->ideal) { F[0] = p->Fc[0]; F[1] = p->Fc[1]; F[2] = p->Fc[2]; }
    else {
        const double e = exp(-p->lam * (t - p->t_seg));
        for (int k = 0; k < 3; ++k) F[k] = p->Fc[k] + p->Fd[k] * e;
    }
    eigenaxis(p, yc + 6, yc + 10, tc);
    wheels(p, y + iw, tc, yc + 10, dOm, tb);
    body_rhs(p, t, yc, F, tb, dc, w);
    for (int k = 0; k < 6; ++k) dy[13 + k] = dc[k] - dy[k];
    for (int k = 6; k < 13; ++k) dy[13 + k] = dc[k];
    if (p->has_obs) {
        memcpy(yc, y + 26, sizeof yc);
        for (int k = 0; k < 6; ++k) yc[k] += y[k];
        body_rhs(p, t, yc, zero, zero, dc, w);
        for (int k = 0; k < 6; ++k) dy[26 + k] = dc[k] - dy[k];
        for (int k = 6; k < 13; ++k) dy[26 + k] = dc[k];
    }
    dy[iw] = dOm[0]; dy[iw + 1] = dOm[1]; dy[iw + 2] = dOm[2];
}

/* ---- DOP853 (scipy's tableau and step control) ------------------------------------------- */
__DOP__

#define NMAX 64

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static double rms(const double *v, const double *sc, int n)
{
    double s = 0.0;
    for (int i = 0; i < n; ++i) { const double x = v[i] / sc[i]; s += x * x; }
    return sqrt(s / n);
}

/* after every accepted step: a wheel beyond its limit is put back on it and the momentum it
   loses goes to the body, so J w + h is unchanged (the overshoot is within the local error) */
static void clamp_wheels(const fp_params *p, double *y)
{
    if (p->ideal) return;
    const int iw = p->has_obs ? 39 : 26;
    for (int k = 0; k < 3; ++k) {
        double Om = y[iw + k], d = 0.0;
        if (Om > p->fw_smax) d = Om - p->fw_smax;
        else if (Om < -p->fw_smax) d = Om + p->fw_smax;
        if (d == 0.0) continue;
        y[iw + k] = Om - d;
        const double dh = p->fw_I * d;               /* body gains dh along axis k */
        y[13 + 10] += p->Ji[0 + k] * dh;
        y[13 + 11] += p->Ji[3 + k] * dh;
        y[13 + 12] += p->Ji[6 + k] * dh;
    }
}

/* ---- distances inside the steps ------------------------------------------------------------
   For each watched pair (body a minus body b at offsets of the reduced state, b < 0: the target)
   the least distance over an accepted step [t, t + h]: d(s), s = (t' - t) / h, is the quintic
   Hermite through the positions, velocities and accelerations at the step's two ends (error
   h^6 / 46080 max |d^(6)|), sampled at WATCH_SUB points; where d . d' turns from negative to
   non-negative between two samples (a minimum inside) the root of d . d' is found by bisection. */
#define WATCH_SUB __WATCH_SUB__

static double sep(const double *y, int a, int b, int k)
{
    return y[a + k] - (b >= 0 ? y[b + k] : 0.0);
}

/* |d(s)| and d . d/ds at s of the quintic with coefficients c[axis][power] */
static void herm_eval(const double c[3][6], double s, double *g, double *q)
{
    double dd = 0.0, dq = 0.0;
    for (int k = 0; k < 3; ++k) {
        const double *e = c[k];
        const double d = ((((e[5] * s + e[4]) * s + e[3]) * s + e[2]) * s + e[1]) * s + e[0];
        const double v = (((5.0 * e[5] * s + 4.0 * e[4]) * s + 3.0 * e[3]) * s + 2.0 * e[2]) * s + e[1];
        dd += d * d;
        dq += d * v;
    }
    *g = sqrt(dd);
    *q = dq;
}

static void watch_step(fp_params *p, double t, double h, const double *y0, const double *f0,
                       const double *y1, const double *f1)
{
    for (int w = 0; w < p->n_watch; ++w) {
        const int a = p->watch_a[w], b = p->watch_b[w];
        double c[3][6], best = p->watch_min[w], tbest = p->watch_t[w], g1 = 0.0, q0 = 0.0, q1;
        for (int k = 0; k < 3; ++k) {
            const double P0 = sep(y0, a, b, k), V0 = h * sep(y0, a, b, k + 3), A0 = h * h * sep(f0, a, b, k + 3);
            const double P1 = sep(y1, a, b, k), V1 = h * sep(y1, a, b, k + 3), A1 = h * h * sep(f1, a, b, k + 3);
            c[k][0] = P0;
            c[k][1] = V0;
            c[k][2] = 0.5 * A0;
            c[k][3] = -10.0 * P0 - 6.0 * V0 - 1.5 * A0 + 10.0 * P1 - 4.0 * V1 + 0.5 * A1;
            c[k][4] = 15.0 * P0 + 8.0 * V0 + 1.5 * A0 - 15.0 * P1 + 7.0 * V1 - A1;
            c[k][5] = -6.0 * P0 - 3.0 * V0 - 0.5 * A0 + 6.0 * P1 - 3.0 * V1 + 0.5 * A1;
            q0 += P0 * V0;
            g1 += P1 * P1;
        }
        for (int j = 1; j <= WATCH_SUB; ++j) {
            const double s0 = (double)(j - 1) / WATCH_SUB, s1 = (double)j / WATCH_SUB;
            double g;
            herm_eval(c, s1, &g, &q1);
            if (j == WATCH_SUB) g = sqrt(g1);          /* the step's end, exactly */
            if (g < best) { best = g; tbest = t + s1 * h; }
            if (q0 < 0.0 && q1 >= 0.0) {
                double lo = s0, hi = s1, gm, qm;
                for (int it = 0; it < 40; ++it) {
                    const double mid = 0.5 * (lo + hi);
                    herm_eval(c, mid, &gm, &qm);
                    if (qm < 0.0) lo = mid; else hi = mid;
                }
                herm_eval(c, 0.5 * (lo + hi), &gm, &qm);
                if (gm < best) { best = gm; tbest = t + 0.5 * (lo + hi) * h; }
            }
            q0 = q1;
        }
        p->watch_min[w] = best;
        p->watch_t[w] = tbest;
    }
}

/* 0: done; 1: step too small; 2: over the wall-clock deadline; 3: too many steps; 4: bad n */
int fp_integrate(fp_params *p, double t0, double t1, double *y, int n, const double *atol,
                 double rtol, double deadline, long max_steps, double *h_io, long *nsteps)
{
    static const double SAFETY = 0.9, MIN_FACTOR = 0.2, MAX_FACTOR = 10.0;
    const double err_exp = -1.0 / 8.0;
    double K[DOP_NS + 1][NMAX], yn[NMAX], tmp[NMAX], sc[NMAX], f0[NMAX], e3[NMAX], e5[NMAX];
    if (n > NMAX) return 4;
    double t = t0;
    *nsteps = 0;
    if (!(t1 > t0)) return 0;
    fp_rhs(p, t, y, f0);
    double h = *h_io;
    if (!(h > 0.0)) {                                  /* scipy's select_initial_step */
        for (int i = 0; i < n; ++i) sc[i] = atol[i] + fabs(y[i]) * rtol;
        const double d0 = rms(y, sc, n), d1 = rms(f0, sc, n);
        double h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
        if (h0 > t1 - t0) h0 = t1 - t0;
        for (int i = 0; i < n; ++i) tmp[i] = y[i] + h0 * f0[i];
        fp_rhs(p, t + h0, tmp, yn);
        for (int i = 0; i < n; ++i) yn[i] -= f0[i];
        const double d2 = rms(yn, sc, n) / h0;
        double h1 = (d1 <= 1e-15 && d2 <= 1e-15) ? fmax(1e-6, h0 * 1e-3)
                                                   : pow(0.01 / fmax(d1, d2), 1.0 / 8.0);
        h = fmin(100.0 * h0, h1);
    }
    while (t < t1) {
        const double min_step = 10.0 * fabs(nextafter(t, INFINITY) - t);
        if (h < min_step) h = min_step;
        int rejected = 0;
        for (;;) {
            if (h < min_step) return 1;
            double tn = t + h;
            if (tn > t1) tn = t1;
            const double hh = tn - t;
            memcpy(K[0], f0, (size_t)n * sizeof(double));
            for (int s = 1; s < DOP_NS; ++s) {
                for (int i = 0; i < n; ++i) {
                    double acc = 0.0;
                    for (int q = 0; q < s; ++q) acc += DOP_A[s][q] * K[q][i];
                    tmp[i] = y[i] + hh * acc;
                }
                fp_rhs(p, t + DOP_C[s] * hh, tmp, K[s]);
            }
            for (int i = 0; i < n; ++i) {
                double acc = 0.0;
                for (int q = 0; q < DOP_NS; ++q) acc += DOP_B[q] * K[q][i];
                yn[i] = y[i] + hh * acc;
            }
            fp_rhs(p, tn, yn, K[DOP_NS]);
            double s5 = 0.0, s3 = 0.0;
            for (int i = 0; i < n; ++i) {
                sc[i] = atol[i] + fmax(fabs(y[i]), fabs(yn[i])) * rtol;
                double a5 = 0.0, a3 = 0.0;
                for (int q = 0; q <= DOP_NS; ++q) { a5 += DOP_E5[q] * K[q][i]; a3 += DOP_E3[q] * K[q][i]; }
                e5[i] = a5 / sc[i]; e3[i] = a3 / sc[i];
                s5 += e5[i] * e5[i]; s3 += e3[i] * e3[i];
            }
            double en = 0.0;
            if (s5 != 0.0 || s3 != 0.0) en = fabs(hh) * s5 / sqrt((s5 + 0.01 * s3) * n);
            if (en < 1.0) {
                if (p->n_watch) watch_step(p, t, hh, y, f0, yn, K[DOP_NS]);
                double fac = en == 0.0 ? MAX_FACTOR : fmin(MAX_FACTOR, SAFETY * pow(en, err_exp));
                if (rejected && fac > 1.0) fac = 1.0;
                const int last = (tn >= t1);
                if (!last || hh >= 0.999 * h) h = hh * fac;   /* a short final step keeps h */
                t = tn;
                memcpy(y, yn, (size_t)n * sizeof(double));
                clamp_wheels(p, y);
                memcpy(f0, K[DOP_NS], (size_t)n * sizeof(double));
                if (memcmp(y, yn, (size_t)n * sizeof(double)) != 0) fp_rhs(p, t, y, f0);
                break;
            }
            h = hh * fmax(MIN_FACTOR, SAFETY * pow(en, err_exp));
            rejected = 1;
        }
        ++*nsteps;
        if (*nsteps >= max_steps) { *h_io = h; return 3; }
        if (deadline > 0.0 && (*nsteps & 15) == 0 && now_s() > deadline) { *h_io = h; return 2; }
    }
    *h_io = h;
    return 0;
}
"""


def _fmt(x) -> str:
    return repr(float(x))


def dop853_c() -> str:
    """scipy's DOP853 tableau as C arrays (exact doubles)."""
    from scipy.integrate._ivp import dop853_coefficients as d

    ns = d.N_STAGES
    A = d.A[:ns, :ns]
    lines = [f"#define DOP_NS {ns}"]
    lines.append(f"static const double DOP_A[{ns}][{ns}] = {{" + ", ".join(
        "{" + ", ".join(_fmt(v) for v in row) + "}" for row in A) + "};")
    lines.append(f"static const double DOP_B[{ns}] = {{" + ", ".join(_fmt(v) for v in d.B) + "};")
    lines.append(f"static const double DOP_C[{ns}] = {{" + ", ".join(_fmt(v) for v in d.C[:ns]) + "};")
    lines.append(f"static const double DOP_E3[{ns + 1}] = {{" + ", ".join(_fmt(v) for v in d.E3) + "};")
    lines.append(f"static const double DOP_E5[{ns + 1}] = {{" + ", ".join(_fmt(v) for v in d.E5) + "};")
    return "\n".join(lines)


def zonal_c() -> str:
    """C statements setting a[0..2] to grad U, U = mu/r [1 - sum_{n=2..6} J_n (R/r)^n P_n(z/r)],
    derived with SymPy (gradient, then common subexpressions)."""
    import sympy as sp

    x, y, z, mu, re = sp.symbols("x y z mu re", real=True)
    J = sp.symbols("J2:7", real=True)
    r = sp.sqrt(x * x + y * y + z * z)
    U = mu / r * (1 - sum(J[n - 2] * (re / r) ** n * sp.legendre(n, z / r) for n in range(2, 7)))
    grads = [sp.diff(U, v) for v in (x, y, z)]
    repl, red = sp.cse(grads, symbols=sp.numbered_symbols("g"), optimizations="basic")
    out = [f"    const double {s} = {sp.ccode(e)};" for s, e in repl]
    out += [f"    a[{i}] = {sp.ccode(e)};" for i, e in enumerate(red)]
    return "\n".join(out)


@lru_cache(maxsize=1)
def source() -> str:
    """The complete C source (SymPy runs here)."""
    from apogen.harness.sim.plant_model import WATCH_SUB

    return (_TEMPLATE.replace("__CDEF__", CDEF).replace("__ZONAL__", zonal_c())
            .replace("__DOP__", dop853_c()).replace("__WATCH_SUB__", str(WATCH_SUB)))


_FLAGS = ["-O2", "-fno-math-errno", "-std=gnu99"]


@lru_cache(maxsize=1)
def build():
    """The compiled module (ffi, lib), from the user's cache when the source is unchanged."""
    import cffi

    from apogen.harness.sim.plant_model import WATCH_SUB

    key = hashlib.sha256((VERSION + _TEMPLATE + CDEF + f"{WATCH_SUB}" + " ".join(_FLAGS) + cffi.__version__
                          + sys.version + _generator_fingerprint()).encode()).hexdigest()[:16]
    name = f"_apogen_fastplant_{key}"

    def make(ffi, _tmp):
        ffi.cdef(CDEF)
        ffi.set_source(name, source(), libraries=["m"], extra_compile_args=_FLAGS)

    mod = cached_extension(name, cache_dir("build"), make)
    return mod.ffi, mod.lib


def _generator_fingerprint() -> str:
    """Versions of what prints the generated parts (SymPy, scipy's tableau)."""
    import scipy
    import sympy

    return f"sympy {sympy.__version__} scipy {scipy.__version__} {Path(__file__).stat().st_size}"
