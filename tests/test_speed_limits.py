"""Joint speed limits: the problem's optional bounds, kept by every solver, and reported."""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np
import pytest

from cheetah_ocp.ddp import DDPOptions
from cheetah_ocp.exceptions import ProblemError
from cheetah_ocp.interior_point import InteriorPointOptions
from cheetah_ocp.ocp_functions import ocp_functions
from cheetah_ocp.problem import JOINT_RATES, Limits, Problem, problem_from_dict, standing_state
from cheetah_ocp.shooting import ShootingOptions
from cheetah_ocp.solve import main
from cheetah_ocp.solvers import solve
from cheetah_ocp.trajectory import evaluate, load_solution, save_solution


@pytest.fixture(scope="module")
def unbounded(small_problem):
    """Ipopt's optimum of the 40 ms drop, its joint speeds unbounded."""
    solution = solve(small_problem, ShootingOptions(), compiled=False)
    assert solution.converged
    return solution


def _bounded(problem: Problem, speed: np.ndarray) -> Problem:
    return dataclasses.replace(problem, limits=dataclasses.replace(problem.limits, joint_speed=speed))


def test_the_named_limits_are_the_urdfs(planar_model):
    assert Limits.for_model(planar_model).joint_speed is None  # the paper's problem bounds no speed
    np.testing.assert_array_equal(Limits.for_model(planar_model, speed_limits=True).joint_speed, [40, 26, 40, 26])


@pytest.mark.parametrize(("speed", "message"), [
    ([40, 26, 40], r"must have shape \(4,\), got \(3,\)"),
    ([40, 26, np.nan, 26], "must be finite"),
    ([40, 0, 40, 26], "must be positive"),
    ([40, -26, 40, 26], "must be positive"),
    ("fast", "must be real numbers"),
])
def test_bad_speed_limits_are_refused(planar_model, speed, message):
    lim = Limits.for_model(planar_model)
    with pytest.raises(ProblemError, match=message):
        dataclasses.replace(lim, joint_speed=speed)


def test_an_initial_joint_rate_beyond_its_limit_is_refused(planar_model):
    x0 = standing_state(0.3)
    x0[JOINT_RATES.start + 3] = 27.0  # hind knee, limit 26 rad/s
    with pytest.raises(ProblemError, match="beyond the joint speed limits: hind_knee_rate"):
        Problem(model=planar_model, limits=Limits.for_model(planar_model, speed_limits=True), x0=x0)
    Problem(model=planar_model, x0=x0)  # without the bound it is a valid drop


def test_speed_limits_round_trip_and_keep_other_fingerprints(small_problem):
    bounded = _bounded(small_problem, [5.0, 6.0, 7.0, 8.0])
    assert "joint_speed_rad_s" not in small_problem.to_dict()["limits"]  # older files and keys stay valid
    assert bounded.fingerprint() != small_problem.fingerprint()
    assert bounded.structure_fingerprint() != small_problem.structure_fingerprint()
    again = problem_from_dict(json.loads(json.dumps(bounded.to_dict())), model=small_problem.model)
    np.testing.assert_array_equal(again.limits.joint_speed, [5, 6, 7, 8])
    assert problem_from_dict(small_problem.to_dict(), model=small_problem.model).limits.joint_speed is None


@pytest.fixture(scope="module")
def bounded(small_problem, unbounded):
    """The 40 ms drop with every joint's speed bounded at 0.6 times its unbounded optimum's largest."""
    return _bounded(small_problem, 0.6 * unbounded.max_joint_speeds())


@pytest.fixture(scope="module")
def ipopt_bounded(bounded):
    return solve(bounded, ShootingOptions(), compiled=False)


@pytest.mark.parametrize("options", [ShootingOptions(), ShootingOptions(backend="fatrop"), InteriorPointOptions()],
                         ids=["ipopt", "fatrop", "ip"])
def test_the_solvers_keep_the_speed_bounds(bounded, unbounded, ipopt_bounded, options, tmp_path):
    speed = bounded.limits.joint_speed
    solution = solve(bounded, options, compiled=False)
    assert solution.converged
    assert np.all(solution.max_joint_speeds() <= speed + 1e-6)
    assert np.all(solution.max_joint_speeds() >= speed - 1e-4)  # ... and at it: the bound binds
    assert solution.cost > unbounded.cost
    assert solution.max_constraint_violation <= 1e-6
    report = solution.report()
    assert report["joint_speed_limits_enforced"] is True
    np.testing.assert_allclose(report["joint_speed_limit_rad_s"], speed)
    loaded = load_solution(save_solution(solution, tmp_path / "bounded.npz"))
    np.testing.assert_array_equal(loaded.problem.limits.joint_speed, speed)
    assert solution.cost == pytest.approx(ipopt_bounded.cost, rel=1e-6)  # one optimum, measured 2e-8 (IP)
    np.testing.assert_allclose(solution.xs, ipopt_bounded.xs, atol=2e-3)


def test_the_interior_points_speed_bound_multipliers_start_a_warm_solve(bounded, small_problem):
    """Its multipliers of the state bounds hold the rates' too (N, 16 + pairs); from them, the drop
    5 deg away converges in fewer iterations."""
    first = solve(bounded, InteriorPointOptions(), compiled=False)
    nc = first.duals[2].shape[1] - 16
    assert first.duals[2].shape == (small_problem.N, 16 + nc) and nc > 0
    neighbour = bounded.with_initial_pitch(bounded.x0[0] + np.deg2rad(5.0))
    cold = solve(neighbour, InteriorPointOptions(), compiled=False)
    guess = (first.xs + (neighbour.x0 - bounded.x0), first.us)
    warm = solve(neighbour, InteriorPointOptions(), guess=guess, duals=first.duals, compiled=False)
    assert cold.converged and warm.converged
    assert warm.iterations < cold.iterations
    assert warm.cost == pytest.approx(cold.cost, rel=1e-6)


def test_the_unbounded_report_compares_with_the_urdfs_limits(unbounded):
    report = unbounded.report()
    assert report["joint_speed_limits_enforced"] is False
    assert report["joint_speed_limit_rad_s"] == [40.0, 26.0, 40.0, 26.0]
    np.testing.assert_array_equal(report["max_joint_speed_rad_s"], np.abs(unbounded.xs[:, 6:]).max(axis=0))


def test_ddp_keeps_the_speed_bounds(planar_model):
    """DDP's relaxed barrier covers the rates: on a 0.1 s drop from 90 deg (dt 5 ms, the collision-free
    box, its own test problem) with every speed bound active it reaches Ipopt's optimum."""
    problem = Problem(model=planar_model, horizon=0.1, dt=0.005,
                      limits=Limits.for_model(planar_model, "collision_free")).with_initial_pitch(np.deg2rad(90.0))
    free = solve(problem, ShootingOptions(), compiled=False)
    bounded = _bounded(problem, 0.6 * free.max_joint_speeds())
    reference = solve(bounded, ShootingOptions(), compiled=False)
    solution = solve(bounded, DDPOptions(), compiled=False)
    assert reference.converged and solution.converged
    assert solution.cost == pytest.approx(reference.cost, rel=1e-6)  # measured 1.1e-8
    assert np.all(solution.max_joint_speeds() <= bounded.limits.joint_speed + 1e-6)  # the relaxed barrier: 9e-10
    assert np.all(solution.max_joint_speeds() >= bounded.limits.joint_speed - 1e-3)


def test_a_violated_speed_bound_counts_as_a_constraint_violation(small_problem, unbounded):
    speed = 0.5 * unbounded.max_joint_speeds()
    functions = ocp_functions(small_problem, compiled=False)
    solution = evaluate(_bounded(small_problem, speed), unbounded.xs, unbounded.us, functions, cost=0.0,
                        status="x", converged=False, iterations=0, solve_time=0.0, solver="ipopt", stats={})
    assert solution.max_constraint_violation == pytest.approx((unbounded.max_joint_speeds() - speed).max())


def test_self_collision_counts_as_a_constraint_violation(planar_model):
    """A robot at rest in self-collision: no gap and no bound violated, but the margins are."""
    problem = Problem(model=planar_model, horizon=0.01, dt=1e-3)
    functions = ocp_functions(problem, compiled=False)
    rng = np.random.default_rng(3)
    joints = rng.uniform(-2.6, 2.6, size=(400, 4))
    margins = np.asarray(functions.collision.map(len(joints))(joints.T)).min(axis=0)
    colliding = joints[np.argmin(margins)]
    assert margins.min() < -0.01
    x = np.r_[0.2, 0.0, colliding, np.zeros(4)]
    problem = problem.with_initial_state(x)
    solution = evaluate(problem, np.tile(x, (problem.N + 1, 1)), np.zeros((problem.N, 4)), functions, cost=0.0,
                        status="x", converged=False, iterations=0, solve_time=0.0, solver="ipopt", stats={})
    assert solution.max_constraint_violation == pytest.approx(-margins.min(), rel=1e-9)
    assert solution.min_link_distance < 0.0  # coal agrees: the links overlap


def test_the_command_line_bounds_and_reports_speeds(capsys):
    assert main(["--pitch", "30", "--horizon", "0.04", "--no-compile", "--speed-limits", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["joint_speed_limits_enforced"] is True
    assert all(s <= lim + 1e-6 for s, lim in zip(report["max_joint_speed_rad_s"], report["joint_speed_limit_rad_s"],
                                                 strict=True))
    assert main(["--pitch", "30", "--horizon", "0.04", "--no-compile", "--speed-limits"]) == 0
    text = capsys.readouterr().out
    assert "max joint speed / limit [rad/s] (bounded): " in text
    assert re.search(r"front_hip \d+\.\d/40, front_knee \d+\.\d/26, hind_hip \d+\.\d/40, hind_knee \d+\.\d/26", text)
    assert main(["--pitch", "30", "--horizon", "0.04", "--no-compile"]) == 0
    text = capsys.readouterr().out
    assert "max joint speed / limit [rad/s] (the URDF's, not bounded: --speed-limits bounds them)" in text
    assert re.search(r"front_knee \d+\.\d/26", text)


@pytest.mark.parametrize("solver", ["ip", "ddp"])
def test_the_command_line_bounds_speeds_with_every_solver(solver, capsys):
    assert main(["--pitch", "30", "--horizon", "0.04", "--no-compile", "--box", "collision_free", "--solver", solver,
                 "--speed-limits", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["solver"] == solver and report["joint_speed_limits_enforced"] is True
