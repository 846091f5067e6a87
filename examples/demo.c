/* A flight-style use of the generated kernels: C99, libm, no allocation.
 * Table B-1 of the dissertation: CWH, n = 0.001 rad/s, r0 = [500 500 500] m, v0 = 0, rf = 0.
 * Prints the two-burn solution for a few transfer times, the status of a singular one, and
 * one SAA rendezvous (Table 5-2 defaults), then the AAPF guidance of Table 6-1 in closed loop
 * (impulses from apo_cwh_aapf_step every second, exact coasting by apo_cwh_stm). */
#include <math.h>
#include <stdio.h>

#include "apo_cwh.h"
#include "apo_guid_cwh.h"
#include "apo_saa.h"

/* Table 6-1 with the 14 obstacles of section 5.2.1: returns the settling time (||r|| <= 10 m). */
static double aapf_table_6_1(double *effort)
{
    static const double obs[42] = {500, 0, 0, -500, 0, 0, 0, 500, 0, 0, -500, 0, 0, 0, 500, 0, 0, -500,
                                   250, 250, 250, 250, -250, 250, 250, 250, -250, 250, -250, -250,
                                   -250, 250, 250, -250, -250, 250, -250, 250, -250, -250, -250, -250};
    static const double obs_v[42] = {0.0};
    const double theta0[6] = {0.002, 0.0, 0.0, 0.002, 0.0, 0.002};
    const double zero[3] = {0.0, 0.0, 0.0};
    const double dt = 1.0;
    double s[6] = {750.0, 0.0, -500.0, 0.5, 2.0, 0.0};
    double phi[36], next[6], dv[3];
    apo_cwh_aapf_state st;
    int k, i, j;
    if (apo_cwh_aapf_init(&st, 0.0012, 1000.0, theta0) != APO_OK || apo_cwh_stm(0.0012, dt, phi) != APO_OK) {
        return -1.0;
    }
    for (k = 0; k < 8000; ++k) {
        if (sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]) <= 10.0) {
            *effort = st.effort;
            return (double)k * dt;
        }
        if (apo_cwh_aapf_step(&st, dt, s, s + 3, zero, zero, obs, obs_v, dv) != APO_OK) {
            return -1.0;
        }
        for (i = 0; i < 3; ++i) {
            s[3 + i] += dv[i];
        }
        for (i = 0; i < 6; ++i) {
            next[i] = 0.0;
            for (j = 0; j < 6; ++j) {
                next[i] += phi[6 * i + j] * s[j];
            }
        }
        for (i = 0; i < 6; ++i) {
            s[i] = next[i];
        }
    }
    *effort = st.effort;
    return -1.0;
}

int main(void)
{
    const double n = 0.001;
    const double r0[3] = {500.0, 500.0, 500.0};
    const double v0[3] = {0.0, 0.0, 0.0};
    const double rf[3] = {0.0, 0.0, 0.0};
    const double horizons[4] = {600.0, 1500.0, 3141.592653589793, 4000.0};
    double dv_i[3], dv_f[3], cost[1];
    int k;

    for (k = 0; k < 4; ++k) {
        int st = apo_cwh_tpbvp(n, horizons[k], r0, v0, rf, dv_i, dv_f);
        int sc = apo_cwh_twoburn_cost(n, horizons[k], r0, v0, rf, cost);
        printf("T=%.1f status=%d cost_status=%d dv_i=[%.6f %.6f %.6f] dv_f=[%.6f %.6f %.6f] cost=%.6f\n",
               horizons[k], st, sc, dv_i[0], dv_i[1], dv_i[2], dv_f[0], dv_f[1], dv_f[2], cost[0]);
    }
    {
        const double a0[3] = {0.3, -0.2, -0.15};
        const double w0[3] = {0.0, 0.0, 0.0};
        const double af[3] = {0.0, 0.0, 0.0};
        int st = apo_saa_tpbvp(20.0, a0, w0, af, dv_i, dv_f);
        printf("SAA T=20 status=%d dv_i=[%.6f %.6f %.6f]\n", st, dv_i[0], dv_i[1], dv_i[2]);
    }
    {
        double effort = 0.0;
        const double ts = aapf_table_6_1(&effort);
        printf("AAPF Table 6-1 settle=%.0f effort=%.6f\n", ts, effort);
    }
    return 0;
}
