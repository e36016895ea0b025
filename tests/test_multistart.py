"""Several starts for one drop: the random starts are feasible, the reflection is a mirror image, the best
optimum is kept."""

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from cheetah_ocp.collision import SelfCollisionChecker
from cheetah_ocp.exceptions import SolverError
from cheetah_ocp.model import load_planar_model
from cheetah_ocp.multistart import opposite_drop, random_starts, reflected, solve_multistart, symmetric_starts
from cheetah_ocp.ocp_functions import build_ocp_functions
from cheetah_ocp.problem import STANDING_JOINTS, Problem


@pytest.fixture(scope="module")
def drop():
    return Problem(horizon=0.05).with_initial_pitch(np.deg2rad(60.0))


def test_random_starts_are_feasible_rollouts(drop):
    starts = random_starts(drop, 3, seed=1, compiled=False)
    step = build_ocp_functions(drop, compiled=False).step
    checker = SelfCollisionChecker()
    lim = drop.limits
    assert len(starts) == 3
    for xs, us in starts:
        assert xs.shape == (drop.N + 1, 10) and us.shape == (drop.N, 4)
        np.testing.assert_allclose(xs[0], drop.x0)
        gaps = np.asarray(step.map(drop.N)(xs[:-1].T, us.T)).T - xs[1:]
        assert np.abs(gaps).max() < 1e-12  # dynamically feasible
        assert np.all(np.abs(us) <= lim.torque)
        assert np.all(xs[:, 2:6] >= lim.joint_lower) and np.all(xs[:, 2:6] <= lim.joint_upper)
        assert min(checker.min_distance(q) for q in xs[::10, 2:6]) >= 0.006
    assert not np.allclose(starts[0][1], starts[1][1])


def test_best_optimum_is_kept(drop):
    best = solve_multistart(drop, starts=2, seed=1, compiled=False)
    runs = best.stats["starts"]
    assert [r["start"] for r in runs] == ["default", "random 1", "random 2"]
    assert best.converged
    assert best.cost == pytest.approx(min(r["cost"] for r in runs if r["converged"]))
    assert best.min_link_distance >= 0.005 - 1e-6
    assert best.iterations == sum(r["iterations"] for r in runs)  # every solve is counted
    assert best.solve_time == pytest.approx(sum(r["solve_time_s"] for r in runs))


def test_torque_fraction_is_validated(drop):
    with pytest.raises(SolverError, match="torque_fraction"):
        random_starts(drop, 1, torque_fraction=0.5, compiled=False)


def test_impossible_starts_are_refused(drop):
    with pytest.raises(SolverError, match="random starts"):
        random_starts(drop, 2, clearance=0.5, max_draws=5, compiled=False)


def test_reflection_is_the_mirror_image_of_the_kinematics():
    """Reflected joint angles put each foot at the mirror image (x -> -x, trunk frame, Pinocchio) of the other
    pair's foot; reflecting twice is the identity."""
    model = load_planar_model().model
    data = model.createData()
    frames = [model.getFrameId(name) for name in ("front_foot", "hind_foot")]

    def feet_xz(joints):
        pin.framesForwardKinematics(model, data, np.r_[0.0, 0.0, 0.0, joints])  # trunk frame = world
        return [data.oMf[f].translation[[0, 2]].copy() for f in frames]

    rng = np.random.default_rng(3)
    xs, us = rng.uniform(-2, 2, (5, 10)), rng.uniform(-1, 1, (4, 4))
    twice = reflected(*reflected(xs, us))
    np.testing.assert_array_equal(twice[0], xs)
    np.testing.assert_array_equal(twice[1], us)
    xs_r, us_r = reflected(xs, us)
    np.testing.assert_array_equal(xs_r[:, :2], -xs[:, :2])  # pitch and its rate
    np.testing.assert_array_equal(us_r, -us[:, [2, 3, 0, 1]])  # the pairs swap
    for x, x_r in zip(xs, xs_r, strict=True):
        front, hind = feet_xz(x[2:6])
        front_r, hind_r = feet_xz(x_r[2:6])
        np.testing.assert_allclose(front_r * [-1, 1], hind, atol=1e-9)
        np.testing.assert_allclose(hind_r * [-1, 1], front, atol=1e-9)


def test_symmetric_starts_fold_the_knees_the_other_way(drop):
    default = solve_multistart(drop, starts=0, compiled=False)
    opposite_problem = opposite_drop(drop)
    np.testing.assert_array_equal(opposite_problem.x0[:2], -drop.x0[:2])
    np.testing.assert_array_equal(opposite_problem.x0[2:], drop.x0[2:])
    opposite = solve_multistart(opposite_problem, starts=0, compiled=False)
    starts = dict(symmetric_starts(drop, default, opposite, compiled=False))
    assert list(starts) == ["reflected", "front + reflected hind", "reflected front + hind"]
    xs_r, us_r = starts["reflected"]
    # starts at the drop's pitch and rate, with the standing pose reflected: knees folding forwards
    np.testing.assert_allclose(xs_r[0, :2], drop.x0[:2], atol=1e-12)
    np.testing.assert_allclose(xs_r[0, 2:6], -np.array(STANDING_JOINTS)[[2, 3, 0, 1]])
    xs, us = starts["front + reflected hind"]
    np.testing.assert_array_equal(xs[:, [2, 3, 6, 7]], default.xs[:, [2, 3, 6, 7]])
    np.testing.assert_array_equal(xs[:, [4, 5, 8, 9]], xs_r[:, [4, 5, 8, 9]])
    np.testing.assert_array_equal(us, np.hstack([default.us[:, :2], us_r[:, 2:]]))
    np.testing.assert_array_equal(xs[:, :2], default.xs[:, :2])
    xs, us = starts["reflected front + hind"]
    np.testing.assert_array_equal(us, np.hstack([us_r[:, :2], default.us[:, 2:]]))


def test_infeasible_nodes_of_the_symmetric_starts_are_the_default_optimum(drop):
    """Nodes where a start leaves the joint box or violates the self-collision margins take the default
    optimum's state; every node of every start is then within the box and the margins."""
    default = solve_multistart(drop, starts=0, compiled=False)
    opposite = solve_multistart(opposite_drop(drop), starts=0, compiled=False)
    xs = opposite.xs.copy()
    xs[10:20, 3] = 2.59  # the reflected front knee would be at -2.59 rad, folded into the thigh
    xs[30:35, 2] = 3.0  # the reflected hind hip at -3 rad, outside the box
    opposite = dataclasses.replace(opposite, xs=xs)
    functions = build_ocp_functions(drop, compiled=False)
    lim = drop.limits
    for name, (xs, _) in symmetric_starts(drop, default, opposite, compiled=False):
        joints = xs[:, 2:6]
        assert np.all(joints >= lim.joint_lower) and np.all(joints <= lim.joint_upper), name
        assert np.asarray(functions.collision.map(len(xs))(joints.T)).min() >= 0, name
        if name != "reflected front + hind":  # it takes the hind pair from the default optimum
            np.testing.assert_array_equal(xs[30:35], default.xs[30:35])


def test_symmetric_multistart_keeps_the_best(drop):
    best = solve_multistart(drop, starts=1, seed=1, compiled=False, symmetric=True)
    runs = best.stats["starts"]
    assert [r["start"] for r in runs] == ["default", "reflected", "front + reflected hind",
                                          "reflected front + hind", "random 1"]
    assert best.converged
    assert best.cost == pytest.approx(min(r["cost"] for r in runs if r["converged"]))
    # the opposite drop's solve is counted too
    assert best.iterations > sum(r["iterations"] for r in runs)
