"""The checks of a Solution (``trajectory.evaluate``): each reports the violation it is for, where it is.

A converged 40 ms drop passes every check; then one flaw at a time is put where only one
check can see it (a torque over its bound, x0 missed, the last node past a joint bound,
a first node in collision, the pitch off the dynamics, a trajectory whose angular momentum
changes), and the check must report that flaw's size. The angular momentum is computed
here from each body's rotational inertia, mass and centre of mass, independently of
Pinocchio's spatial algebra.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from cheetah_ocp.collision import collision_checker
from cheetah_ocp.ocp_functions import ocp_functions
from cheetah_ocp.problem import JOINT_ANGLES, Problem
from cheetah_ocp.shooting import solve_shooting
from cheetah_ocp.simulation import angular_momentum, total_angular_momentum
from cheetah_ocp.trajectory import evaluate

REPORT = {"cost": 0.0, "status": "x", "converged": False, "iterations": 0, "solve_time": 0.0, "solver": "ipopt",
          "stats": {}}


@pytest.fixture(scope="module")
def drop(planar_model):
    """A converged 40 ms drop from 30 deg and its stage functions."""
    problem = Problem(model=planar_model, horizon=0.04).with_initial_pitch(np.deg2rad(30.0))
    solution = solve_shooting(problem, compiled=False)
    assert solution.converged
    return solution, ocp_functions(problem, compiled=False)


def _checked(problem, xs, us, functions):
    return evaluate(problem, xs, us, functions, **REPORT)


def _rollout(functions, x0, steps):
    """States (steps + 1, 10) of a zero-torque RK4 rollout from x0."""
    rolled = np.asarray(functions.step.mapaccum(steps)(x0, np.zeros((4, steps)))).T
    return np.vstack([x0, rolled])


def _momenta(model, qs, vs):
    """Angular momentum about the whole robot's centre of mass, y component [kg m^2/s], per node: of
    the trunk (the root body) and of all bodies, each ``R I_c R' w + m (c_i - c) x v_i``."""
    m, data = model.model, model.model.createData()
    trunk, total = [], []
    for q, v in zip(qs, vs, strict=True):
        pin.forwardKinematics(m, data, q, v)
        com = pin.centerOfMass(m, data, q, v)
        bodies = []
        for i in range(1, m.njoints):
            inertia, pose, twist = m.inertias[i], data.oMi[i], data.v[i]  # twist: in the joint's frame
            rotation = pose.rotation
            omega = rotation @ twist.angular
            centre = pose.act(inertia.lever)
            centre_velocity = rotation @ (twist.linear + np.cross(twist.angular, inertia.lever))
            spin = rotation @ inertia.inertia @ rotation.T @ omega
            bodies.append((spin + inertia.mass * np.cross(centre - com, centre_velocity))[1])
        trunk.append(bodies[0])
        total.append(sum(bodies))
    return np.array(trunk), np.array(total)


def test_a_converged_drop_passes_every_check(drop):
    solution, functions = drop
    checked = _checked(solution.problem, solution.xs, solution.us, functions)
    assert checked.max_constraint_violation < 1e-6 and checked.resimulation_gap_deg < 1e-3
    assert checked.angular_momentum_drift < 1e-8 and checked.min_link_distance > 0


def test_a_torque_over_its_bound_is_the_violation(drop):
    solution, functions = drop
    us = solution.us.copy()
    us[7, 2] = solution.problem.limits.torque[2] + 1.5  # the RK4 gap it opens is about 0.03
    assert _checked(solution.problem, solution.xs, us, functions).max_constraint_violation == pytest.approx(
        1.5, abs=1e-9)


def test_a_missed_initial_state_is_the_violation(drop):
    solution, functions = drop
    elsewhere = solution.problem.with_initial_pitch(np.deg2rad(30.0) + 0.02)
    assert _checked(elsewhere, solution.xs, solution.us, functions).max_constraint_violation == pytest.approx(
        0.02, abs=1e-9)


def test_the_last_node_past_a_joint_bound_is_the_violation(drop):
    """The front hip swings at 2 rad/s without torque; the bound lies 1 mrad below its last node only."""
    solution, functions = drop
    problem = solution.problem
    x0 = problem.x0.copy()
    x0[6] = 2.0
    xs = _rollout(functions, x0, problem.N)
    assert np.all(np.diff(xs[:, 2]) > 0)
    upper = problem.limits.joint_upper.copy()
    upper[0] = xs[-1, 2] - 1e-3
    bounded = dataclasses.replace(problem.with_initial_state(x0),
                                  limits=dataclasses.replace(problem.limits, joint_upper=upper))
    assert _checked(bounded, xs, np.zeros((problem.N, 4)), functions).max_constraint_violation == pytest.approx(
        1e-3, abs=1e-9)


def _leaving_a_collision(functions, steps):
    """Zero-torque rollout from a pose whose hind leg is inside the trunk, the joints moving out along
    the worst margin's gradient (4 rad/s), and the margins' Jacobian there."""
    joints = np.array([0.78, -1.58, -1.0, -0.3])
    margins, jacobian = (np.asarray(out) for out in functions.collision_jac(joints))
    worst = int(np.argmin(margins))
    assert margins[worst] < 0
    x0 = np.concatenate([[0.5, 0.0], joints, 4.0 * jacobian[worst] / np.linalg.norm(jacobian[worst])])
    return _rollout(functions, x0, steps)


def test_a_first_node_in_collision_is_the_violation(drop):
    """The first node is the deepest by the margins, and coal sees the links overlap."""
    solution, functions = drop
    problem = solution.problem
    xs = _leaving_a_collision(functions, problem.N)
    per_node = np.asarray(functions.collision.map(problem.N + 1)(xs[:, JOINT_ANGLES].T)).min(axis=0)
    assert int(np.argmin(per_node)) == 0
    checked = _checked(problem.with_initial_state(xs[0]), xs, np.zeros((problem.N, 4)), functions)
    assert checked.max_constraint_violation == pytest.approx(-per_node.min(), abs=1e-9)
    assert checked.min_link_distance < 0


def test_the_closest_links_are_found_at_the_first_node(drop):
    """Once the links are apart, going on outwards: coal's distance grows from the first node, which
    holds the smallest."""
    solution, functions = drop
    problem = solution.problem
    checker = collision_checker(problem.model.urdf)
    leaving = _leaving_a_collision(functions, 4 * problem.N)
    apart = next(x for x in leaving if checker.min_distance(x[JOINT_ANGLES]) > 1e-3)
    xs = _rollout(functions, apart, problem.N)
    distances = [checker.min_distance(x[JOINT_ANGLES]) for x in xs]
    assert int(np.argmin(distances)) == 0 and distances[-1] > distances[0] > 0
    checked = _checked(problem.with_initial_state(apart), xs, np.zeros((problem.N, 4)), functions)
    assert checked.min_link_distance == pytest.approx(distances[0], abs=1e-12)
    assert checked.closest_links == checker.closest_pair(apart[JOINT_ANGLES])[0]


def test_a_pitch_off_the_dynamics_is_the_resimulation_gap(drop):
    """The pitch moved by 0.01 rad from node 20 on: the rollout of the torques from x0 does not follow."""
    solution, functions = drop
    xs = solution.xs.copy()
    xs[20:, 0] += 0.01
    gap = _checked(solution.problem, xs, solution.us, functions).resimulation_gap_deg
    assert np.rad2deg(0.01) - 1e-3 <= gap <= np.rad2deg(0.01) + 1e-3


@pytest.mark.parametrize("flaw", ["pitch rate ramp", "joint angle ramp"])
def test_the_drift_is_the_largest_change_of_the_angular_momentum(drop, flaw, planar_model):
    """A trajectory that is not a free fall: its momentum changes, and the drift is the largest
    change from the first node, of the trajectory's own states (not of a re-simulation)."""
    solution, functions = drop
    xs = solution.xs.copy()
    ramp = np.linspace(0.0, 1.0, len(xs))
    if flaw == "pitch rate ramp":
        xs[:, 1] += 0.5 * ramp
    else:
        xs[:, JOINT_ANGLES] += 0.2 * ramp[:, None]
    checked = _checked(solution.problem, xs, solution.us, functions)
    trunk, total = _momenta(planar_model, checked.q, checked.v)
    np.testing.assert_allclose(total_angular_momentum(planar_model, checked.q, checked.v), total, rtol=0, atol=1e-10)
    parts = angular_momentum(planar_model, checked.q, checked.v)
    np.testing.assert_allclose(parts["trunk"], trunk, rtol=0, atol=1e-10)
    np.testing.assert_allclose(parts["trunk"] + parts["legs"], total, rtol=0, atol=1e-10)
    drift = np.abs(total - total[0]).max()
    assert drift > 1e-2
    assert checked.angular_momentum_drift == pytest.approx(drift, rel=1e-9)
