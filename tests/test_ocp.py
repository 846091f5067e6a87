"""The chapter 4 optimal-control baselines (apogen.harness.ocp) against independent facts.

Minimum-time rendezvous (section 4.3.1), the thrust bounded per inertial axis: over 50 s the
differential gravity between the two spacecraft is about n^2 |dr| ~ 1e-3 m/s^2, a thousandth of
the bound, so each axis is nearly a rest-to-rest double integrator, whose minimum time is
2 sqrt(d / f_max); the axis with the largest inertial offset sets T. The control must be bang-bang
on the transcription, and the control flown through DOP853 must meet the target."""
import numpy as np
import pytest

from apogen.harness.ocp import rendezvous as R


@pytest.fixture(scope="module")
def min_time():
    return R.min_time(N=24)


def test_min_time_is_the_double_integrator_time_of_the_largest_inertial_offset(min_time):
    d = np.abs(R.CHASER0[:3] - R.TARGET0[:3])
    bound = 2 * np.sqrt(d.max() / R.F_MAX)  # 49.80 s for the 619.9 m x offset
    assert min_time.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    assert abs(min_time.T - bound) <= 5e-3 * bound, (min_time.T, bound)


def test_min_time_control_is_bang_bang(min_time):
    at_bound = np.abs(np.abs(min_time.u) - R.F_MAX) <= 1e-3 * R.F_MAX
    assert at_bound.mean() >= 0.9, at_bound.mean()
    assert np.all(np.abs(min_time.u) <= R.F_MAX * (1 + 1e-6))


def test_min_time_control_flown_by_dop853_meets_the_target(min_time):
    miss = R.repropagate(min_time)
    assert np.linalg.norm(miss[:3]) <= 1e-3 and np.linalg.norm(miss[3:]) <= 1e-5, miss
