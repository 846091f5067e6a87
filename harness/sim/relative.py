"""Relative states of the plant: a body relative to the target in the target's LVLH frame
(``apogen.harness.check.reference.lvlh``: x radial, y along-track, z orbit normal), velocity as
seen in the rotating frame, ``v_rel = C (v_c - v_t) - w x r_rel``, from absolute ECI states or
from the ECI differences the plant carries, and the inverse maps.
"""
from __future__ import annotations

import numpy as np

from apogen.harness.check.reference import lvlh


def relative_lvlh(yt, yc):
    """Chaser relative to target in the target's LVLH frame: (r_rel (m), v_rel (m/s) as seen in
    the rotating frame). yt, yc: states whose first six entries are r_eci, v_eci."""
    rt, vt = np.asarray(yt[0:3], float), np.asarray(yt[3:6], float)
    C, w = lvlh(rt, vt)
    r = C @ (np.asarray(yc[0:3], float) - rt)
    v = C @ (np.asarray(yc[3:6], float) - vt) - np.cross(w, r)
    return r, v


def relative_lvlh_diff(yt, dr_eci, dv_eci):
    """As `relative_lvlh` from the ECI differences (rc - rt, vc - vt) directly."""
    C, w = lvlh(np.asarray(yt[0:3], float), np.asarray(yt[3:6], float))
    r = C @ np.asarray(dr_eci, float)
    return r, C @ np.asarray(dv_eci, float) - np.cross(w, r)


def lvlh_to_eci(yt, r_rel, v_rel):
    """Inverse of `relative_lvlh`: the chaser's (r_eci, v_eci)."""
    rt, vt = np.asarray(yt[0:3], float), np.asarray(yt[3:6], float)
    dr, dv = lvlh_to_eci_diff(yt, r_rel, v_rel)
    return rt + dr, vt + dv


def lvlh_to_eci_diff(yt, r_rel, v_rel):
    """ECI differences (rc - rt, vc - vt) of an LVLH relative state."""
    C, w = lvlh(np.asarray(yt[0:3], float), np.asarray(yt[3:6], float))
    r_rel = np.asarray(r_rel, float)
    return C.T @ r_rel, C.T @ (np.asarray(v_rel, float) + np.cross(w, r_rel))
