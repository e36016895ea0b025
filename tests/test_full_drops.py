"""The issue's acceptance drops at full size (N = 500, dt = 1 ms): run with ``pytest -m slow``."""

import numpy as np
import pytest

from cheetah_ocp.problem import Problem
from cheetah_ocp.shooting import ShootingOptions, solve_shooting


@pytest.mark.slow
@pytest.mark.parametrize("pitch_deg", [-90, -60, -30, 0, 30, 60, 90])
def test_full_drop_lands(pitch_deg, planar_model):
    problem = Problem(model=planar_model).with_initial_pitch(np.deg2rad(pitch_deg))
    s = solve_shooting(problem, ShootingOptions(threads=2))
    assert s.converged, s.status
    lim = problem.limits
    assert np.all(np.abs(s.us) <= lim.torque + 1e-6)
    assert np.all(s.xs[:, 2:6] >= lim.joint_lower - 1e-6) and np.all(s.xs[:, 2:6] <= lim.joint_upper + 1e-6)
    assert s.resimulation_gap_deg <= 0.01
    assert s.angular_momentum_drift <= 1e-6
    if abs(pitch_deg) == 90:
        assert abs(np.rad2deg(s.final_pitch)) <= 4.0
