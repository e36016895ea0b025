"""The issue's acceptance drops at full size (N = 500, dt = 1 ms).

The interior point's drops on the default problem (about 20 s in all on a warm compile
cache) and its mirrored-hind landings within 4 deg run in the default suite, so that CI
checks the issue's criteria; Ipopt's, the collision-free box's and the other multi-starts'
with ``pytest -m slow``.
"""

import itertools

import numpy as np
import pytest

from cheetah_ocp.collision import CLEARANCE
from cheetah_ocp.interior_point import InteriorPointOptions, solve_interior_point
from cheetah_ocp.multistart import solve_multistart
from cheetah_ocp.problem import Limits, Problem
from cheetah_ocp.shooting import ShootingOptions, solve_shooting

_SOLVED: dict = {}


def _cases(*axes: list, fast) -> list:
    """Every combination of the axes, marked slow unless ``fast(*combination)``."""
    return [pytest.param(*case, marks=() if fast(*case) else pytest.mark.slow)
            for case in itertools.product(*axes)]


def _solve(model, pitch_deg, box, solver="ipopt"):
    key = (model.variant, pitch_deg, box, solver)
    if key not in _SOLVED:
        problem = Problem(model=model, limits=Limits.for_model(model, box)).with_initial_pitch(np.deg2rad(pitch_deg))
        solution = (solve_interior_point(problem) if solver == "ip" else
                    solve_shooting(problem, ShootingOptions(threads=2)))
        _SOLVED[key] = problem, solution
    return _SOLVED[key]


@pytest.mark.parametrize(("pitch_deg", "box", "solver"), _cases(
    [-90, -60, -30, 0, 30, 60, 90], ["mechanical", "collision_free"], ["ipopt", "ip"],
    fast=lambda pitch_deg, box, solver: (box, solver) == ("mechanical", "ip")))
def test_full_drop_is_optimal_physical_and_collision_free(pitch_deg, box, solver, planar_model):
    problem, s = _solve(planar_model, pitch_deg, box, solver)
    assert s.converged, s.status
    if solver == "ip":  # its KKT conditions, as it measured them at the end (Ipopt's: Solve_Succeeded)
        tol = InteriorPointOptions().tol
        assert max(s.stats["stationarity"], s.stats["primal"], s.stats["complementarity"]) <= tol
    lim = problem.limits
    assert np.all(np.abs(s.us) <= lim.torque + 1e-6)
    assert np.all(s.xs[:, 2:6] >= lim.joint_lower - 1e-6) and np.all(s.xs[:, 2:6] <= lim.joint_upper + 1e-6)
    assert s.resimulation_gap_deg <= 0.01
    assert s.angular_momentum_drift <= 1e-6
    # coal, on the URDF's collision geometry, at every node: the motion is free of self-collision
    assert s.min_link_distance >= CLEARANCE - 1e-6, s.closest_links


@pytest.mark.parametrize(("pitch_deg", "solver"), _cases(
    [-90, 90], ["ipopt", "ip"], fast=lambda pitch_deg, solver: solver == "ip"))
def test_default_problem_lands_within_5_deg(pitch_deg, solver, planar_model):
    """Collision-free landings from +-90 deg: within 5 deg (the issue asks 4; see the next test)."""
    _, s = _solve(planar_model, pitch_deg, "mechanical", solver)
    assert abs(np.rad2deg(s.final_pitch)) <= 5.0


@pytest.mark.slow
@pytest.mark.parametrize("pitch_deg", [
    -90,
    pytest.param(90, marks=pytest.mark.xfail(strict=True, reason=(
        "known gap: the default start reaches the +4.37 deg optimum (cost about 1556); the best of five "
        "random starts (seed 0), the symmetric starts and the mirrored-hind start land +3.55 to +3.61 "
        "(cost 1361.0-1361.5, the next tests; docs/solver.md)"))),
])
def test_default_problem_lands_within_4_deg(pitch_deg, planar_model):
    _, s = _solve(planar_model, pitch_deg, "mechanical")
    assert abs(np.rad2deg(s.final_pitch)) <= 4.0


@pytest.mark.slow
@pytest.mark.parametrize("pitch_deg", [-90, 90])
def test_multistart_lands_within_4_deg(pitch_deg, planar_model):
    problem = Problem(model=planar_model).with_initial_pitch(np.deg2rad(pitch_deg))
    s = solve_multistart(problem, starts=4, options=ShootingOptions(threads=2))
    assert s.converged and s.min_link_distance >= CLEARANCE - 1e-6
    assert abs(np.rad2deg(s.final_pitch)) <= 4.0


@pytest.mark.parametrize(("pitch_deg", "solver", "starts"), _cases(
    [-90, 90], ["ipopt", "ip"], ["symmetric", "mirrored_hind"],
    fast=lambda pitch_deg, solver, starts: (solver, starts) == ("ip", "mirrored_hind")))
def test_seed_free_starts_land_within_4_deg(pitch_deg, solver, starts, planar_model):
    """The default start and the three symmetric ones (knees folding the other way: five solves), or the
    mirrored-hind one (the hind knees folding forwards: two solves and two box solves)."""
    problem = Problem(model=planar_model).with_initial_pitch(np.deg2rad(pitch_deg))
    options = InteriorPointOptions() if solver == "ip" else ShootingOptions(threads=2)
    s = solve_multistart(problem, starts=0, options=options, **{starts: True})
    assert s.converged and s.min_link_distance >= CLEARANCE - 1e-6
    assert abs(np.rad2deg(s.final_pitch)) <= 4.0
    assert s.stats["opposite_drop" if starts == "symmetric" else "opposite_box"]["used"]
    # both reach lower optima than the default start's, whose hind knees fold forwards (docs/solver.md)
    assert s.stats["kept_start"] != "default" and s.xs[:, 5].max() > 2.0
