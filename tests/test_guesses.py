"""A guess's checks and the repair of its nodes in deep self-collision (``cheetah_ocp.guesses``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cheetah_ocp.collision import CLEARANCE, collision_checker
from cheetah_ocp.ddp import DDPOptions
from cheetah_ocp.exceptions import GuessError, SolverError
from cheetah_ocp.guesses import checked_duals, checked_guess, repaired, shifted
from cheetah_ocp.interior_point import InteriorPointOptions
from cheetah_ocp.ocp_functions import ocp_functions
from cheetah_ocp.problem import JOINT_ANGLES, Limits, Problem, standing_state
from cheetah_ocp.shooting import ShootingOptions, shooting_nlp
from cheetah_ocp.solvers import solve

#: Joint angles (front hip, front knee, hind hip, hind knee) [rad] where the boots overlap:
#: the smooth margin (bound less the clearance) and coal's distance, both measured.
DEEP = (1.283, -0.823, 0.583, -1.523)  # margin -21.3 mm, coal -15.9 mm
SHALLOW = (1.499, -0.499, 0.499, -1.499)  # margin -13.4 mm, coal -8.0 mm
CLEAR = (1.391, -0.661, 0.541, -1.511)  # margin +2.7 mm, coal +5.0 mm


@pytest.fixture(scope="module")
def problem(planar_model) -> Problem:
    return Problem(model=planar_model, horizon=0.1)


def _guess(problem: Problem) -> np.ndarray:
    xs = np.tile(problem.x0, (problem.N + 1, 1))
    xs[:, 1] = 0.3  # a pitch rate, kept where the joints are not repaired
    xs[10:20, JOINT_ANGLES] = DEEP
    xs[30:35, JOINT_ANGLES] = SHALLOW
    xs[50:55, JOINT_ANGLES] = CLEAR
    xs[60, JOINT_ANGLES] = (2.7, -1.578, 0.778, -1.578)  # front hip beyond its bound (2.6 rad)
    return xs


def test_the_configurations_overlap_as_measured(problem):
    margin = ocp_functions(problem).collision
    checker = collision_checker(problem.model.urdf)
    for q, bound, distance in [(DEEP, -0.0213, -0.0159), (SHALLOW, -0.0134, -0.0080), (CLEAR, 0.0027, 0.0050)]:
        assert float(np.asarray(margin(np.array(q))).min()) == pytest.approx(bound, abs=1e-4)
        assert checker.min_distance(np.array(q)) == pytest.approx(distance, abs=1e-4)  # coal: the real geometry


def test_repair_replaces_exactly_the_nodes_below_the_depth(problem):
    xs = _guess(problem)
    fixed, count = repaired(problem, xs, problem.x0, depth=0.015)
    assert count == 10
    np.testing.assert_array_equal(fixed[10:20], np.tile(problem.x0, (10, 1)))
    keep = np.ones(len(xs), dtype=bool)
    keep[10:20] = False
    np.testing.assert_array_equal(fixed[keep], xs[keep])
    assert xs[10, 2] == DEEP[0]  # the input is not modified
    # Every node below zero, at depth 0; the one outside the box only with ``box``.
    assert repaired(problem, xs, problem.x0)[1] == 15
    fixed, count = repaired(problem, xs, problem.x0, box=True)
    assert count == 16 and np.array_equal(fixed[60], problem.x0)
    # The repaired states (x0) are collision-free.
    margins = np.asarray(ocp_functions(problem).collision.map(len(fixed))(fixed[:, JOINT_ANGLES].T))
    assert margins[:, 10:35].min() >= 0


def test_repair_takes_a_whole_trajectory_to_move_toward(problem):
    xs = _guess(problem)
    toward = xs.copy()
    toward[:, JOINT_ANGLES] = CLEAR
    fixed, count = repaired(problem, xs, toward, depth=0.0)
    assert count == 15
    np.testing.assert_array_equal(fixed[30:35], toward[30:35])


def test_repair_moves_a_node_only_as_far_as_the_margin_asks(problem):
    """With ``to_margin``, a repaired node moves on the straight line to x0 (every state component) to a
    point whose margins are at least ``to_margin``: partway, as x0's margins are larger."""
    xs = _guess(problem)
    margin = ocp_functions(problem).collision
    assert float(np.asarray(margin(problem.x0[JOINT_ANGLES])).min()) > 0.05  # x0 is well clear
    fixed, count = repaired(problem, xs, problem.x0, depth=0.0, to_margin=0.01)
    assert count == 15
    for k in (*range(10, 20), *range(30, 35)):
        moved = np.flatnonzero(problem.x0 != xs[k])
        fraction = (fixed[k, moved] - xs[k, moved]) / (problem.x0[moved] - xs[k, moved])
        assert np.allclose(fraction, fraction[0], atol=1e-9) and 0 < fraction[0] < 1  # on the segment, partway
        assert float(np.asarray(margin(fixed[k, JOINT_ANGLES])).min()) >= 0.01
        # Bisection's last halving: 2^-20 of the way less does not reach the margin.
        less = xs[k] + (fraction[0] - 2.0**-20) * (problem.x0 - xs[k])
        assert float(np.asarray(margin(less[JOINT_ANGLES])).min()) < 0.01
    np.testing.assert_array_equal(fixed[50:55], xs[50:55])  # clear nodes are left alone


def test_repair_toward_a_trajectory_keeps_the_box(problem):
    """``to_margin`` with a whole trajectory to move toward, and the box checked: the node outside the
    box (front hip 2.7 rad) comes back inside it, the colliding ones clear by the margin."""
    xs = _guess(problem)
    toward = np.tile(problem.x0, (len(xs), 1))
    toward[:, 2] = 1.0  # another collision-free pose, inside the box
    margin = ocp_functions(problem).collision
    assert float(np.asarray(margin(toward[0, JOINT_ANGLES])).min()) > 0.01
    fixed, count = repaired(problem, xs, toward, to_margin=0.01, box=True)
    assert count == 16
    lim = problem.limits
    assert np.all(fixed[:, JOINT_ANGLES] >= lim.joint_lower) and np.all(fixed[:, JOINT_ANGLES] <= lim.joint_upper)
    assert 1.0 < fixed[60, 2] <= lim.joint_upper[0]  # moved toward the trajectory, only partway
    margins = np.asarray(margin.map(len(fixed))(fixed[:, JOINT_ANGLES].T)).min(axis=0)
    assert margins[10:20].min() >= 0.01 and margins[30:35].min() >= 0.01


def test_without_the_constraint_only_the_box_is_checked(planar_model):
    problem = Problem(model=planar_model, horizon=0.1, limits=Limits.for_model(planar_model, "collision_free"))
    xs = _guess(problem)
    assert problem.limits.self_collision_clearance is None
    assert repaired(problem, xs, problem.x0)[1] == 0
    fixed, count = repaired(problem, xs, problem.x0, box=True)
    assert count >= 1 and np.array_equal(fixed[60], problem.x0)  # the front hip at 2.7 rad


@pytest.mark.parametrize("options", [InteriorPointOptions(), ShootingOptions(), ShootingOptions(backend="fatrop"),
                                     DDPOptions()], ids=["ip", "ipopt", "fatrop", "ddp"])
def test_every_solver_refuses_bad_guesses(problem, options):
    """Each solver's public entry checks a guess before it solves: shape, NaN, inf."""
    xs, us = problem.cold_start_guess()
    nan_us, inf_xs = us.copy(), xs.copy()
    nan_us[7, 2], inf_xs[5, 1] = np.nan, np.inf
    for guess, message in [
        ((np.zeros((3, 10)), us), r"the guess's states must have shape \(101, 10\), got \(3, 10\)"),
        ((xs, np.zeros((100, 3))), r"the guess's torques must have shape \(100, 4\), got \(100, 3\)"),
        ((xs, nan_us), "the guess's torques must be finite, got 1 non-finite values"),
        ((inf_xs, us), "the guess's states must be finite, got 1 non-finite values"),
    ]:
        with pytest.raises(SolverError, match=message):
            solve(problem, options, guess=guess, compiled=False)


def test_bad_guesses_are_refused(problem):
    xs, us = problem.cold_start_guess()
    with pytest.raises(SolverError, match=r"the guess's states must have shape \(101, 10\), got \(3, 10\)"):
        checked_guess(problem, (np.zeros((3, 10)), us))
    bad = us.copy()
    bad[7, 2] = np.nan
    with pytest.raises(SolverError, match="the guess's torques must be finite"):
        checked_guess(problem, (xs, bad))
    copied, _ = checked_guess(problem, (xs.astype(np.float32), us))
    assert copied.dtype == float
    copied, _ = checked_guess(problem, (xs, us))
    assert not np.shares_memory(copied, xs)  # the caller's arrays are never changed
    for guess, message in [((xs,), "two arrays"), ((xs, us, us), "two arrays"), (xs, "two arrays"),
                           ((xs, [[0.0], [0.0, 1.0]]), "torques must be an array of shape .* got nested sequences"),
                           ((xs + 0j, us), "states must be real numbers, got dtype complex128"),
                           ((xs.astype(str), us), "states must be real numbers"),
                           ((xs + 1e20, us), r"the guess holds 1e\+20 in magnitude, above 10000"),
                           ((xs, np.full_like(us, -np.finfo(float).max)), "above 10000")]:
        with pytest.raises(SolverError, match=message):
            checked_guess(problem, guess)


@pytest.fixture(scope="module")
def tiny(planar_model) -> Problem:
    """20 ms at dt 1 ms (N = 20): refusals build the solvers' functions, they solve nothing."""
    return Problem(model=planar_model, horizon=0.02)


def _dual_shapes(problem: Problem, options) -> list[tuple[int, ...]]:
    """The shapes of ``Solution.duals`` of the solver the options are of."""
    if isinstance(options, ShootingOptions):
        nlp = shooting_nlp(problem, compiled=False)
        return [nlp.lbg.shape, nlp.lbw.shape]
    N, nx, nu, nc = problem.N, problem.nx, problem.nu, ocp_functions(problem, compiled=False).nc
    return [(N, nx), (N, 2 * nu), (N, 2 * nu + nc)]


@pytest.mark.parametrize("options", [ShootingOptions(), InteriorPointOptions()], ids=["ipopt", "ip"])
@pytest.mark.parametrize("case", ["not a sequence", "strings", "ragged", "one too many", "nan"])
def test_every_solver_refuses_bad_duals_in_one_line(tiny, options, case):
    """Ipopt's and the interior point's multipliers: a GuessError of one line naming the problem, no numpy error."""
    shapes = _dual_shapes(tiny, options)
    good = [np.ones(shape) for shape in shapes]
    nan = np.ones(shapes[0])
    nan.flat[3] = np.nan
    duals, message = {
        "not a sequence": (5, rf"duals must be {len(shapes)} arrays, .*, got int$"),
        "strings": ([np.full(shape, "1.0") for shape in shapes],
                    r"duals\[0\] \(\w+\) must be real numbers, got dtype <U3"),
        "ragged": ([[[0.0], [0.0, 1.0]], *good[1:]],
                   rf"duals\[0\] \(\w+\) must be an array of shape \({shapes[0][0]},.*unequal lengths"),
        "one too many": ([*good, good[0]], rf"duals must be {len(shapes)} arrays, .*, got {len(shapes) + 1} arrays$"),
        "nan": ([nan, *good[1:]], r"duals\[0\] \(\w+\) must be finite, got 1 non-finite values"),
    }[case]
    with pytest.raises(GuessError, match=message) as refused:
        solve(tiny, options, duals=duals, compiled=False)
    assert "\n" not in str(refused.value)


@pytest.mark.parametrize("which", [1, 2], ids=["torque bounds", "state bounds and margins"])
def test_the_interior_point_refuses_bound_multipliers_that_are_not_positive(tiny, which):
    """Its bounds' multipliers must be positive (the gaps' may have any sign)."""
    duals = [np.ones(shape) for shape in _dual_shapes(tiny, InteriorPointOptions())]
    duals[0] *= -1.0  # the gaps' multipliers: any sign
    duals[which][2, 1] = -1.0
    with pytest.raises(GuessError, match=rf"duals\[{which}\] \(.*\) must be positive \(multipliers of bounds\)"):
        solve(tiny, InteriorPointOptions(), duals=duals, compiled=False)


def test_checked_duals_copies_to_floats_and_names_the_wrong_entry():
    shapes = {"gaps": (2, 3), "bounds": (2,)}
    gaps, bounds = [[1, 2, 3], [4, 5, 6]], np.array([0.5, 2.0], dtype=np.float32)
    checked = checked_duals((gaps, bounds), shapes, "the interior point", positive=["bounds"])
    assert [d.dtype for d in checked] == [float, float]
    np.testing.assert_array_equal(checked[0], gaps)
    assert not np.shares_memory(checked[1], bounds)
    as_float = np.array([0.5, 2.0])  # a float64 array is copied too: the caller's is never changed
    assert not np.shares_memory(checked_duals((gaps, as_float), shapes, "the interior point")[1], as_float)
    for duals, message in [
        ((gaps, np.zeros(3)), r"duals\[1\] \(bounds\) must have shape \(2,\), got \(3,\)"),
        ((gaps, [0.5, 0.0]), r"duals\[1\] \(bounds\) must be positive \(multipliers of bounds\), got minimum 0"),
        ((gaps, [0.5, 1j]), r"duals\[1\] \(bounds\) must be real numbers, got dtype complex128"),
        ((gaps, [0.5, np.inf]), r"duals\[1\] \(bounds\) must be finite"),
        ((gaps,), r"duals must be 2 arrays, gaps \(2, 3\), bounds \(2,\) \(the interior point's Solution.duals\), "
                  r"got 1 arrays"),
        (np.ones((2, 3)), r"got ndarray"),
    ]:
        with pytest.raises(GuessError, match=message):
            checked_duals(duals, shapes, "the interior point", positive=["bounds"])
    # Without ``positive`` the same signs pass (Ipopt's multipliers have either sign).
    assert checked_duals((gaps, [-0.5, 0.0]), shapes, "Ipopt")[1].tolist() == [-0.5, 0.0]


@pytest.mark.parametrize("depth", [-0.01, float("nan")])
def test_bad_repair_depths_are_refused(depth):
    with pytest.raises(SolverError, match="repair_depth must be >= 0"):
        ShootingOptions(repair_depth=depth)
    with pytest.raises(SolverError, match="repair_depth must be >= 0"):
        InteriorPointOptions(repair_depth=depth)
    with pytest.raises(SolverError, match="repair_depth must be >= 0"):
        DDPOptions(repair_depth=depth)


@pytest.fixture(scope="module")
def boots(planar_model) -> Problem:
    """60 ms asked to push the front boot 16 mm into the hind one: the constraint is active at the optimum."""
    start, target = standing_state(), standing_state()
    start[JOINT_ANGLES] = (1.067, -1.147, 0.667, -1.547)  # 54 mm apart
    target[JOINT_ANGLES] = DEEP
    return Problem(model=planar_model, horizon=0.06, dt=1e-3, x0=start, x_des=target)


@pytest.mark.parametrize("options", [InteriorPointOptions(), ShootingOptions(), DDPOptions()],
                         ids=["ip", "ipopt", "ddp"])
def test_solvers_repair_overlapping_nodes(boots, options):
    """A guess whose boots overlap by 24 mm (coal) at 25 of 61 nodes, as a network's prediction might: the
    solvers repair those nodes and reach the cold start's optimum (measured: 7, 7 and 9 iterations).
    Without the repair the interior point took 44 iterations to another optimum (89.38), Ipopt 35;
    DDP, which keeps its iterates collision-free, refuses such a guess."""
    cold = solve(boots, options)
    xs = cold.xs.copy()
    xs[20:45, JOINT_ANGLES] = (1.6, -0.5, 0.4, -1.4)
    assert collision_checker(boots.model.urdf).min_distance(xs[30, JOINT_ANGLES]) < -0.02
    warm = solve(boots, options, guess=(xs, cold.us))
    assert cold.converged and warm.converged
    assert warm.stats["repaired_nodes"] == 25
    assert warm.cost == pytest.approx(cold.cost, rel=1e-6)
    assert warm.min_link_distance >= CLEARANCE - 1e-5  # coal, on the solution
    assert warm.iterations < cold.iterations
    assert warm.solve_time > 0
    unrepaired = dataclasses.replace(options, repair_depth=None)
    if isinstance(options, DDPOptions):
        with pytest.raises(SolverError, match="the guess violates the self-collision constraint"):
            solve(boots, unrepaired, guess=(xs, cold.us))
    else:
        assert "repaired_nodes" not in solve(boots, unrepaired, guess=(xs, cold.us)).stats


def test_ddp_starts_from_another_solvers_optimum(boots):
    """Ipopt's optimum has an active margin a little below zero (measured -1e-8), which DDP's log
    barrier cannot take: DDP moves that node just inside (``bound_push``) and converges at once
    (measured 9 iterations; refused before, and with ``repair_depth=None``). From the IP's optimum
    (margins positive) nothing is repaired (measured 2 iterations)."""
    ipopt, ip = solve(boots, ShootingOptions()), solve(boots, InteriorPointOptions())
    margin = ocp_functions(boots).collision
    assert np.asarray(margin.map(len(ipopt.xs))(ipopt.xs[:, JOINT_ANGLES].T)).min() < 0
    from_ipopt = solve(boots, DDPOptions(), guess=(ipopt.xs, ipopt.us))
    assert from_ipopt.converged and from_ipopt.stats["repaired_nodes"] >= 1
    assert from_ipopt.cost == pytest.approx(ipopt.cost, rel=1e-6)
    from_ip = solve(boots, DDPOptions(), guess=(ip.xs, ip.us))
    assert from_ip.converged and from_ip.stats["repaired_nodes"] == 0 and from_ip.iterations <= 3


def test_shifted_moves_a_neighbours_solution_to_the_drop(boots):
    """``shifted``: another drop's states moved by the change of x0, so they start at this drop's x0."""
    neighbour = boots.with_initial_state(boots.x0 + np.r_[0.05, 0.1, np.zeros(8)])
    other = solve(neighbour, InteriorPointOptions())
    xs = shifted(boots, other)
    np.testing.assert_allclose(xs[0], boots.x0, atol=1e-12)
    np.testing.assert_allclose(xs - other.xs, np.tile(boots.x0 - neighbour.x0, (len(xs), 1)), atol=1e-12)
