"""Several starts for one drop: the random starts are feasible, the reflection is a mirror image, the best
optimum is kept."""

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from cheetah_ocp import interior_point, multistart, shooting
from cheetah_ocp.collision import SelfCollisionChecker
from cheetah_ocp.ddp import DDPOptions
from cheetah_ocp.exceptions import SolverError
from cheetah_ocp.interior_point import InteriorPointOptions
from cheetah_ocp.model import load_planar_model
from cheetah_ocp.multistart import (
    mirrored_hind_start,
    opposite_drop,
    random_starts,
    reflected,
    solve_multistart,
    symmetric_starts,
)
from cheetah_ocp.ocp_functions import build_ocp_functions
from cheetah_ocp.problem import Limits, Problem
from cheetah_ocp.shooting import ShootingOptions
from cheetah_ocp.solvers import collision_free_box_start, solve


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
    # the starts reach the same optimum here (to 1e-8): which is kept is test_the_cheapest_converged_start_is_kept's
    kept = min((r for r in runs if r["converged"]), key=lambda r: r["cost"])
    assert best.stats["kept_start"] == kept["start"] and best.cost == kept["cost"]
    assert best.min_link_distance >= 0.005 - 1e-6
    assert best.iterations == sum(r["iterations"] for r in runs)  # every solve is counted
    assert best.solve_time == pytest.approx(sum(r["solve_time_s"] for r in runs))


def test_torque_fraction_is_validated(drop):
    with pytest.raises(SolverError, match="torque_fraction"):
        random_starts(drop, 1, torque_fraction=0.5, compiled=False)


def test_impossible_starts_are_refused(drop):
    with pytest.raises(SolverError, match="random starts"):
        random_starts(drop, 2, clearance=0.099, max_draws=5, compiled=False)  # the standing pose: 96 mm


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"count": -1}, "count must be an integer >= 0"),
    ({"count": 1, "max_draws": -1}, "max_draws must be an integer >= 0"),
    ({"count": 1, "clearance": float("nan")}, r"clearance must be in \[0, 0.1\) m"),
    ({"count": 1, "clearance": 0.5}, r"clearance must be in \[0, 0.1\) m"),
])
def test_bad_counts_and_clearances_are_refused(drop, kwargs, message):
    with pytest.raises(SolverError, match=message):
        random_starts(drop, compiled=False, **kwargs)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"starts": -1}, "starts must be an integer >= 0"),
    ({"seed": -1}, "seed must be an integer >= 0, got -1"),
    ({"seed": 0.5}, "seed must be an integer >= 0, got 0.5"),
    ({"options": DDPOptions()}, "options must be ShootingOptions or InteriorPointOptions, got DDPOptions"),
    ({"symmetric": "no"}, "symmetric must be True or False, got 'no'"),
    ({"mirrored_hind": 1}, "mirrored_hind must be True or False, got 1"),
])
def test_bad_arguments_are_refused_before_any_draw_or_solve(drop, monkeypatch, kwargs, message):
    monkeypatch.setattr(multistart, "solve", lambda *args, **kwargs: pytest.fail("solved"))
    monkeypatch.setattr(multistart, "random_starts", lambda *args, **kwargs: pytest.fail("drew random starts"))
    with pytest.raises(SolverError, match=message) as refused:
        solve_multistart(drop, compiled=False, **kwargs)
    assert "\n" not in str(refused.value)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"seed": -1}, "seed must be an integer >= 0, got -1"),
    ({"clearance": "0.01"}, r"clearance must be in \[0, 0.1\) m, got '0.01'"),
    ({"torque_fraction": "0.1"}, r"torque_fraction must be in \(0, 1/3\] .*, got '0.1'"),
    ({"torque_fraction": float("nan")}, r"torque_fraction must be in \(0, 1/3\]"),
    ({"torque_fraction": True}, r"torque_fraction must be in \(0, 1/3\] .*, got True"),
])
def test_random_starts_refuse_bad_arguments_before_any_draw(drop, monkeypatch, kwargs, message):
    monkeypatch.setattr(multistart, "ocp_functions", lambda *args, **kwargs: pytest.fail("built the rollout"))
    with pytest.raises(SolverError, match=message):
        random_starts(drop, 1, compiled=False, **kwargs)


@pytest.mark.parametrize("cheaper", [0.8, 1.2])
def test_the_cheapest_converged_start_is_kept(drop, monkeypatch, cheaper):
    """The kept optimum is the cheapest converged one (the last start's, or the default's), even when a
    failed start ends lower."""
    real = solve_multistart(drop, starts=0, compiled=False)
    outcomes = iter([real, dataclasses.replace(real, cost=real.cost / 2, converged=False, status="max_iter"),
                     dataclasses.replace(real, cost=real.cost * cheaper)])
    monkeypatch.setattr(multistart, "solve", lambda *args, **kwargs: next(outcomes))
    monkeypatch.setattr(multistart, "random_starts",
                        lambda problem, count, *args, **kwargs: [(real.xs, real.us)] * count)
    best = solve_multistart(drop, starts=2, compiled=False)
    assert best.converged and best.cost == min(real.cost, real.cost * cheaper)
    assert best.stats["kept_start"] == ("random 2" if cheaper < 1 else "default")
    assert [r["converged"] for r in best.stats["starts"]] == [True, False, True]


def test_reflection_is_the_mirror_image_of_the_kinematics():
    """Reflected joint angles put each foot at the mirror image (x -> -x, trunk frame, Pinocchio) of the other
    pair's foot, and reflected rates move it at the mirror image of that foot's velocity; reflecting twice is
    the identity."""
    model = load_planar_model().model
    data = model.createData()
    frames = [model.getFrameId(name) for name in ("front_foot", "hind_foot")]

    def feet_xz(joints, rates):
        """Positions and velocities (x, z) of the two feet in the trunk frame."""
        pin.forwardKinematics(model, data, np.r_[0.0, 0.0, 0.0, joints], np.r_[0.0, 0.0, 0.0, rates])
        pin.updateFramePlacements(model, data)
        return [(data.oMf[f].translation[[0, 2]].copy(),
                 pin.getFrameVelocity(model, data, f, pin.LOCAL_WORLD_ALIGNED).linear[[0, 2]].copy())
                for f in frames]

    rng = np.random.default_rng(3)
    xs, us = rng.uniform(-2, 2, (5, 10)), rng.uniform(-1, 1, (4, 4))
    twice = reflected(*reflected(xs, us))
    np.testing.assert_array_equal(twice[0], xs)
    np.testing.assert_array_equal(twice[1], us)
    xs_r, us_r = reflected(xs, us)
    np.testing.assert_array_equal(xs_r[:, :2], -xs[:, :2])  # pitch and its rate
    np.testing.assert_array_equal(us_r, -us[:, [2, 3, 0, 1]])  # the pairs swap
    mirror = np.array([-1.0, 1.0])
    for x, x_r in zip(xs, xs_r, strict=True):
        front, hind = feet_xz(x[2:6], x[6:])
        front_r, hind_r = feet_xz(x_r[2:6], x_r[6:])
        for reflected_foot, foot in ((front_r, hind), (hind_r, front)):
            np.testing.assert_allclose(reflected_foot[0] * mirror, foot[0], atol=1e-9)  # position
            np.testing.assert_allclose(reflected_foot[1] * mirror, foot[1], atol=1e-9)  # velocity


def test_the_dynamics_are_symmetric_under_the_reflection():
    """The reflected state and torques give the reflected state derivative (CasADi ABA from Pinocchio)."""
    f = build_ocp_functions(Problem(horizon=0.05), compiled=False).dynamics.f
    rng = np.random.default_rng(5)
    xs, us = rng.uniform(-2, 2, (6, 10)), rng.uniform(-20, 20, (6, 4))
    xs_r, us_r = reflected(xs, us)
    for x, u, x_r, u_r in zip(xs, us, xs_r, us_r, strict=True):
        xdot = np.asarray(f(x, u)).ravel()
        expected, _ = reflected(xdot[None], u[None])
        np.testing.assert_allclose(np.asarray(f(x_r, u_r)).ravel(), expected[0], rtol=1e-12, atol=1e-9)


def test_the_collision_geometry_is_symmetric_under_the_reflection():
    """coal's smallest distance between links is the same for joint angles and their reflection."""
    checker = SelfCollisionChecker()
    rng = np.random.default_rng(7)
    for q in rng.uniform(-2.6, 2.6, (40, 4)):
        assert checker.min_distance(-q[[2, 3, 0, 1]]) == pytest.approx(checker.min_distance(q), abs=1e-5)


def test_the_opposite_drop_turns_the_other_way():
    x0 = np.array([0.7, 2.0, 0.6, -1.4, 0.9, -1.7, 0.3, -0.2, 0.5, 0.1])
    problem = Problem(horizon=0.05).with_initial_state(x0)
    np.testing.assert_array_equal(opposite_drop(problem).x0, np.r_[-0.7, -2.0, x0[2:]])


def _unrepaired(default, opposite):
    """The three symmetric starts as built before any repair (expected values, written out)."""
    xs_r, us_r = -opposite.xs[:, [0, 1, 4, 5, 2, 3, 8, 9, 6, 7]], -opposite.us[:, [2, 3, 0, 1]]
    a = np.hstack([default.xs[:, :2], default.xs[:, 2:4], xs_r[:, 4:6], default.xs[:, 6:8], xs_r[:, 8:]])
    b = np.hstack([default.xs[:, :2], xs_r[:, 2:4], default.xs[:, 4:6], xs_r[:, 6:8], default.xs[:, 8:]])
    return {"reflected": (xs_r, us_r),
            "front + reflected hind": (a, np.hstack([default.us[:, :2], us_r[:, 2:]])),
            "reflected front + hind": (b, np.hstack([us_r[:, :2], default.us[:, 2:]]))}


def test_symmetric_starts_fold_the_knees_the_other_way(drop):
    default = solve_multistart(drop, starts=0, compiled=False)
    opposite = solve_multistart(opposite_drop(drop), starts=0, compiled=False)
    starts = symmetric_starts(drop, default, opposite, compiled=False)
    expected = _unrepaired(default, opposite)
    assert [name for name, _, _ in starts] == list(expected)
    for name, (xs, us), repaired in starts:
        assert repaired == 0, name  # the reflected standing pose is collision-free
        np.testing.assert_array_equal(xs[0], drop.x0)
        np.testing.assert_array_equal(xs[1:], expected[name][0][1:])
        np.testing.assert_array_equal(us, expected[name][1])
    # The starts the code built, by sign: the opposite optimum bends its knees backwards (negative),
    # so the reflected pairs fold them forwards, the pairs kept from the default start backwards.
    built = {name: xs for name, (xs, _), _ in starts}
    assert np.all(opposite.xs[:, [3, 5]] < 0) and np.all(default.xs[:, [3, 5]] < 0)
    assert np.all(built["reflected"][1:, [3, 5]] > 0)
    assert np.all(built["front + reflected hind"][1:, 3] < 0) and np.all(built["front + reflected hind"][1:, 5] > 0)
    assert np.all(built["reflected front + hind"][1:, 3] > 0) and np.all(built["reflected front + hind"][1:, 5] < 0)
    # and the reflected pitch is the drop's: the opposite drop's pitch and rate, negated
    np.testing.assert_allclose(built["reflected"][1:, :2], -opposite.xs[1:, :2], atol=0)


def test_infeasible_nodes_of_the_symmetric_starts_are_the_default_optimum(drop):
    """Nodes where a start leaves the joint box or violates the self-collision margins take the default
    optimum's state, the others and the torques are kept; every node is then within the box and the margins."""
    default = solve_multistart(drop, starts=0, compiled=False)
    opposite = solve_multistart(opposite_drop(drop), starts=0, compiled=False)
    xs = opposite.xs.copy()
    xs[10:20, 3] = 2.59  # the reflected hind knee at -2.59 rad, folded into its thigh
    xs[30:35, 2] = 3.0  # the reflected hind hip at -3 rad, outside the box
    xs[40:45, 4] = 3.0  # the reflected front hip at -3 rad
    opposite = dataclasses.replace(opposite, xs=xs)
    expected = _unrepaired(default, opposite)
    functions = build_ocp_functions(drop, compiled=False)
    lim = drop.limits
    for name, (xs, us), repaired in symmetric_starts(drop, default, opposite, compiled=False):
        joints = xs[:, 2:6]
        assert np.all(joints >= lim.joint_lower) and np.all(joints <= lim.joint_upper), name
        assert np.asarray(functions.collision.map(len(xs))(joints.T)).min() >= 0, name
        changed = np.flatnonzero(np.any(xs[1:] != expected[name][0][1:], axis=1)) + 1
        assert len(changed) == repaired > 0, name
        np.testing.assert_array_equal(xs[changed], default.xs[changed])
        np.testing.assert_array_equal(us, expected[name][1])
        faulty = [30, 40] if name == "reflected" else [30] if name == "front + reflected hind" else [40]
        assert set(faulty) <= set(changed), name


def test_symmetric_multistart_keeps_the_best(drop):
    best = solve_multistart(drop, starts=1, seed=1, compiled=False, symmetric=True)
    runs = best.stats["starts"]
    assert [r["start"] for r in runs] == ["default", "reflected", "front + reflected hind",
                                          "reflected front + hind", "random 1"]
    assert best.converged
    kept = min((r for r in runs if r["converged"]), key=lambda r: r["cost"])
    assert best.stats["kept_start"] == kept["start"] and best.cost == kept["cost"]
    opposite = best.stats["opposite_drop"]
    assert opposite["used"] and opposite["converged"]
    # the opposite drop's solve is counted too
    assert best.iterations == sum(r["iterations"] for r in runs) + opposite["iterations"]
    assert best.solve_time == pytest.approx(sum(r["solve_time_s"] for r in runs) + opposite["solve_time_s"])


@pytest.mark.parametrize("box", ["paper", "collision_free"])
def test_symmetric_starts_refuse_a_one_sided_box(drop, box):
    problem = Problem(horizon=0.05, limits=Limits.for_model(drop.model, box)).with_initial_pitch(1.0)
    with pytest.raises(SolverError, match="symmetric starts need a joint box"):
        solve_multistart(problem, starts=0, compiled=False, symmetric=True)


@pytest.mark.parametrize(("field", "bound", "name"), [
    ("torque", [36.0, 52.0, 30.0, 52.0], "torque"),
    ("joint_speed", [40.0, 26.0, 30.0, 26.0], "joint speed"),
])
def test_symmetric_starts_refuse_unequal_front_and_hind_bounds(drop, field, bound, name, monkeypatch):
    monkeypatch.setattr(multistart, "solve", lambda *args, **kwargs: pytest.fail("solved"))  # refused first
    limits = dataclasses.replace(drop.limits, **{field: np.array(bound)})
    with pytest.raises(SolverError, match=f"same {name} bounds on the front and hind pairs"):
        solve_multistart(dataclasses.replace(drop, limits=limits), starts=0, compiled=False, symmetric=True)


def test_a_level_drop_at_rest_is_its_own_opposite():
    drop = Problem(horizon=0.02)
    best = solve_multistart(drop, starts=0, compiled=False, symmetric=True)
    assert best.stats["opposite_drop"]["used"]
    # solved once: the default start's solve is the opposite drop's
    assert best.iterations == sum(r["iterations"] for r in best.stats["starts"])


def _box_start(problem):
    return collision_free_box_start(problem, InteriorPointOptions(), compiled=False)


@pytest.fixture
def box_solves(monkeypatch):
    """The problems each box stage was solved for (every solver's cold start passes through here)."""
    solved = []
    for module in (interior_point, shooting):
        def counting(problem, *args, original=module.collision_free_box_start, **kwargs):
            solved.append(problem.x0.copy())
            return original(problem, *args, **kwargs)

        monkeypatch.setattr(module, "collision_free_box_start", counting)
    return solved


def test_the_mirrored_hind_start_takes_the_opposite_drops_front_pair_reflected(drop):
    box, opposite_box = _box_start(drop), _box_start(opposite_drop(drop))
    (xs, us), repaired = mirrored_hind_start(drop, box, opposite_box, compiled=False)
    expected_xs, expected_us = _unrepaired(box, opposite_box)["front + reflected hind"]
    assert repaired == 0
    np.testing.assert_array_equal(xs[0], drop.x0)
    np.testing.assert_array_equal(xs[1:], expected_xs[1:])
    np.testing.assert_array_equal(us, expected_us)
    # the box keeps the hind knee folding backwards; in the start it folds forwards
    assert box.xs[:, 5].max() < 0 < xs[1:, 5].min()


def test_symmetric_and_mirrored_hind_starts_refuse_optima_of_other_drops(drop):
    """Their inputs must be the drop's and the opposite drop's: swapped, or of another type, they are refused."""
    box, opposite_box = _box_start(drop), _box_start(opposite_drop(drop))
    with pytest.raises(SolverError, match="opposite_box is not of the drop it must be of"):
        mirrored_hind_start(drop, box, box, compiled=False)
    with pytest.raises(SolverError, match="box is not of the drop it must be of"):
        mirrored_hind_start(drop, opposite_box, opposite_box, compiled=False)
    with pytest.raises(SolverError, match="default must be a Solution, got BoxStart"):
        symmetric_starts(drop, box, opposite_box, compiled=False)


def test_infeasible_nodes_of_the_mirrored_hind_start_are_the_box_optimum(drop):
    box, opposite_box = _box_start(drop), _box_start(opposite_drop(drop))
    xs = opposite_box.xs.copy()
    xs[10:20, 3] = 2.59  # the reflected hind knee at -2.59 rad, folded into its thigh
    xs[30:35, 2] = 3.0  # the reflected hind hip at -3 rad, outside the box
    opposite_box = dataclasses.replace(opposite_box, xs=xs)
    expected = _unrepaired(box, opposite_box)["front + reflected hind"][0]
    (xs, _), repaired = mirrored_hind_start(drop, box, opposite_box, compiled=False)
    lim = drop.limits
    joints = xs[:, 2:6]
    assert np.all(joints >= lim.joint_lower) and np.all(joints <= lim.joint_upper)
    functions = build_ocp_functions(drop, compiled=False)
    assert np.asarray(functions.collision.map(len(xs))(joints.T)).min() >= 0
    changed = np.flatnonzero(np.any(xs[1:] != expected[1:], axis=1)) + 1
    assert len(changed) == repaired > 0 and {10, 30} <= set(changed)
    np.testing.assert_array_equal(xs[changed], box.xs[changed])


@pytest.mark.parametrize("options", [InteriorPointOptions(), ShootingOptions()], ids=["ip", "ipopt"])
def test_the_mirrored_hind_multistart_solves_each_box_once(drop, options, box_solves):
    """The drop's box stage is its default start's, solved once: the default start's result is a plain
    cold solve's (iterates, stats, options), and every solve and box solve is counted once in the totals."""
    plain = solve(drop, options, compiled=False)
    box_solves.clear()
    best = solve_multistart(drop, starts=0, options=options, compiled=False, mirrored_hind=True)
    assert [x0[0] for x0 in box_solves] == [drop.x0[0], -drop.x0[0]]
    runs = best.stats["starts"]
    assert [r["start"] for r in runs] == ["default", "mirrored hind"]
    default = dict(runs[0], solve_time_s=None)
    assert default == dict(multistart._run_summary("default", plain), solve_time_s=None)
    assert best.converged and best.cost == pytest.approx(min(r["cost"] for r in runs))
    opposite = best.stats["opposite_box"]
    assert opposite["used"] and opposite["converged"]
    assert best.iterations == sum(r["iterations"] for r in runs) + opposite["iterations"]
    assert best.solve_time == pytest.approx(sum(r["solve_time_s"] for r in runs) + opposite["solve_time_s"])
    if best.stats["kept_start"] == "default":
        assert best.stats["options"] == plain.stats["options"]
        assert best.stats["start"].keys() == plain.stats["start"].keys()
        assert best.stats["start"]["cost"] == plain.stats["start"]["cost"]


def test_the_mirrored_hind_and_symmetric_starts_share_the_box_solves(drop, box_solves):
    best = solve_multistart(drop, starts=0, options=InteriorPointOptions(), compiled=False, symmetric=True,
                            mirrored_hind=True)
    assert [x0[0] for x0 in box_solves] == [drop.x0[0], -drop.x0[0]]  # the opposite drop's solve starts at its box
    runs = best.stats["starts"]
    assert [r["start"] for r in runs] == ["default", "mirrored hind", "reflected", "front + reflected hind",
                                          "reflected front + hind"]
    opposite = best.stats["opposite_drop"]
    assert opposite["iterations"] > best.stats["opposite_box"]["iterations"]  # the box stage counted in it
    assert best.iterations == sum(r["iterations"] for r in runs) + opposite["iterations"]


def test_the_mirrored_hind_multistart_from_rest_counts_the_box_solve(drop):
    options = InteriorPointOptions(start="rest")
    best = solve_multistart(drop, starts=0, options=options, compiled=False, mirrored_hind=True)
    runs = best.stats["starts"]
    assert runs[0]["iterations"] == solve(drop, options, compiled=False).iterations
    assert best.iterations == (sum(r["iterations"] for r in runs) + _box_start(drop).iterations
                               + best.stats["opposite_box"]["iterations"])


def test_a_level_drop_at_rest_is_its_own_opposite_box(box_solves):
    drop = Problem(horizon=0.02)
    best = solve_multistart(drop, starts=0, compiled=False, options=InteriorPointOptions(), mirrored_hind=True)
    assert len(box_solves) == 1
    assert best.iterations == sum(r["iterations"] for r in best.stats["starts"])


@pytest.mark.parametrize("change, message", [
    (lambda p: dataclasses.replace(p, limits=Limits.for_model(p.model, "paper")),
     "mirrored-hind starts need a joint box"),
    (lambda p: dataclasses.replace(p, limits=dataclasses.replace(p.limits, self_collision_clearance=None)),
     "mirrored-hind start needs the self-collision constraint"),
    (lambda p: p.with_initial_state(np.r_[p.x0[:2], 0.778, -1.578, 0.2, -1.578, np.zeros(4)]),
     "joint angles inside the collision-free box"),
])
def test_the_mirrored_hind_start_refuses_what_it_cannot_start(drop, change, message):
    with pytest.raises(SolverError, match=message):
        solve_multistart(change(drop), starts=0, compiled=False, mirrored_hind=True)


def test_a_box_start_starts_only_the_cold_start_of_its_own_drop(drop):
    box = _box_start(drop)
    guess = drop.cold_start_guess()
    for options in (InteriorPointOptions(), ShootingOptions()):
        with pytest.raises(SolverError, match="box_start starts only a cold start"):
            solve(drop, options, guess=guess, box_start=box, compiled=False)
        with pytest.raises(SolverError, match="box_start starts only a cold start"):
            solve(drop, dataclasses.replace(options, start="rest"), box_start=box, compiled=False)
        with pytest.raises(SolverError, match="box_start is of another drop"):
            solve(opposite_drop(drop), options, box_start=box, compiled=False)
    weaker = dataclasses.replace(drop, limits=dataclasses.replace(drop.limits, torque=0.3 * drop.limits.torque))
    ipopt_box = collision_free_box_start(drop, ShootingOptions(), compiled=False)
    for problem, options, given in [(weaker, InteriorPointOptions(), box),  # another problem, the same x0
                                    (drop, InteriorPointOptions(), ipopt_box),  # another solver's
                                    (drop, InteriorPointOptions(tol=1e-6), box),  # other options
                                    (drop, ShootingOptions(tol=1e-6), ipopt_box)]:
        with pytest.raises(SolverError, match="box_start was solved for another problem, solver or options"):
            solve(problem, options, box_start=given, compiled=False)
    assert solve(drop, ShootingOptions(), box_start=ipopt_box, compiled=False).converged
    with pytest.raises(SolverError, match="no box start"):
        solve(drop, DDPOptions(), box_start=box, compiled=False)


def test_random_starts_that_cannot_be_drawn_fail_before_any_solve(drop, monkeypatch):
    """Too many random starts for the draws: refused before a solve or a box solve runs."""
    solved = []

    def refuse(problem, count, seed, compiled):
        raise SolverError(f"only 5 of {count} random starts kept the joint box")

    monkeypatch.setattr(multistart, "solve", lambda *args, **kwargs: solved.append(args))
    monkeypatch.setattr(multistart, "collision_free_box_start", lambda *args, **kwargs: solved.append(args))
    monkeypatch.setattr(multistart, "random_starts", refuse)
    with pytest.raises(SolverError, match="only 5 of 6 random starts"):
        solve_multistart(drop, 6, mirrored_hind=True, compiled=False)
    assert solved == []
