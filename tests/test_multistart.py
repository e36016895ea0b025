"""Several starts for one drop: the random starts are feasible, the best optimum is kept."""

import numpy as np
import pytest

from cheetah_ocp.collision import SelfCollisionChecker
from cheetah_ocp.exceptions import SolverError
from cheetah_ocp.multistart import random_starts, solve_multistart
from cheetah_ocp.ocp_functions import build_ocp_functions
from cheetah_ocp.problem import Problem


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
