"""The issue's acceptance drops at full size (N = 500, dt = 1 ms): run with ``pytest -m slow``."""

import numpy as np
import pytest

from cheetah_ocp.problem import Limits, Problem
from cheetah_ocp.shooting import ShootingOptions, solve_shooting


def _solve(model, pitch_deg, box):
    problem = Problem(model=model, limits=Limits.for_model(model, box)).with_initial_pitch(np.deg2rad(pitch_deg))
    return problem, solve_shooting(problem, ShootingOptions(threads=2))


@pytest.mark.slow
@pytest.mark.parametrize("box", ["collision_free", "paper"])
@pytest.mark.parametrize("pitch_deg", [-90, -60, -30, 0, 30, 60, 90])
def test_full_drop_is_optimal_and_physical(pitch_deg, box, planar_model):
    problem, s = _solve(planar_model, pitch_deg, box)
    assert s.converged, s.status
    lim = problem.limits
    assert np.all(np.abs(s.us) <= lim.torque + 1e-6)
    assert np.all(s.xs[:, 2:6] >= lim.joint_lower - 1e-6) and np.all(s.xs[:, 2:6] <= lim.joint_upper + 1e-6)
    assert s.resimulation_gap_deg <= 0.01
    assert s.angular_momentum_drift <= 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("pitch_deg", [-90, 90])
def test_paper_box_lands_within_4_deg(pitch_deg, planar_model):
    _, s = _solve(planar_model, pitch_deg, "paper")
    assert abs(np.rad2deg(s.final_pitch)) <= 4.0


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="known gap: with the collision-free box the +-90 deg drops end at ~19 deg "
                                       "(docs/solver.md); needs collision constraints in the OCP")
@pytest.mark.parametrize("pitch_deg", [-90, 90])
def test_collision_free_box_lands_within_4_deg(pitch_deg, planar_model):
    _, s = _solve(planar_model, pitch_deg, "collision_free")
    assert abs(np.rad2deg(s.final_pitch)) <= 4.0
