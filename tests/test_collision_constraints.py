"""The self-collision constraints: kinematics against Pinocchio, bounds against coal,
derivatives against finite differences, and an optimum that they stop at the clearance."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from cheetah_ocp.collision import CLEARANCE, SelfCollisionChecker
from cheetah_ocp.collision_constraints import CollisionConstraints, _Section
from cheetah_ocp.exceptions import ModelError, ProblemError, SolverError
from cheetah_ocp.ocp_functions import build_ocp_functions
from cheetah_ocp.problem import JOINT_BOXES, Limits, Problem, standing_state
from cheetah_ocp.shooting import ShootingOptions, solve_shooting

BOX = (np.array(JOINT_BOXES["mechanical"][0]), np.array(JOINT_BOXES["mechanical"][1]))


@pytest.fixture(scope="module")
def bounds():
    return CollisionConstraints(clearance=CLEARANCE)


@pytest.fixture(scope="module")
def checker():
    return SelfCollisionChecker()


def _samples(n, seed):
    return np.random.default_rng(seed).uniform(*BOX, size=(n, 4))


def test_pairs_are_the_non_adjacent_bodies(bounds):
    """Trunk vs lower legs and every front body vs every hind body; no adjacent pair."""
    assert set(bounds.pairs) == {
        ("trunk", "front_knee"), ("trunk", "hind_knee"), ("front_hip", "hind_hip"),
        ("front_hip", "hind_knee"), ("front_knee", "hind_hip"), ("front_knee", "hind_knee")}
    assert all(n >= 1 for n in bounds.terms)


def test_discs_cover_the_shapes_placed_by_pinocchio(bounds, checker):
    """Points sampled on every collision shape, placed by Pinocchio's kinematics, lie in its discs."""
    model, geom = checker.model, checker.geometry
    data, geom_data = model.createData(), pin.GeometryData(geom)
    rng = np.random.default_rng(3)
    for joints in _samples(20, 4):
        pin.updateGeometryPlacements(model, data, geom, geom_data, checker.configuration(joints))
        links, centres, radii = bounds.discs(joints)
        for obj, placement in zip(geom.geometryObjects, geom_data.oMg, strict=True):
            link = model.frames[obj.parentFrame].name
            mine = np.array([name == link for name in links])
            local = _surface_points(obj.geometry, rng)
            world = (placement.rotation @ local.T).T + placement.translation
            d = np.linalg.norm(world[:, None, [0, 2]] - centres[None, mine], axis=2) - radii[None, mine]
            assert d.min(axis=1).max() <= 1e-9, link


def _surface_points(shape, rng, n=200):
    """Points on the boundary of a coal box, cylinder or sphere, in its own frame."""
    u = rng.uniform(-1.0, 1.0, size=(n, 3))
    name = type(shape).__name__
    if name == "Box":
        k = rng.integers(0, 3, n)
        u[np.arange(n), k] = np.sign(u[np.arange(n), k])
        return u * np.asarray(shape.halfSide)
    if name == "Sphere":
        return shape.radius * u / np.linalg.norm(u, axis=1, keepdims=True)
    angle = rng.uniform(0, 2 * np.pi, n)
    return np.column_stack([shape.radius * np.cos(angle), shape.radius * np.sin(angle), shape.halfLength * u[:, 2]])


def test_bounds_keep_the_clearance_where_coal_does(bounds, checker):
    """Where every bound keeps the clearance, coal finds no pair of links closer than it."""
    joints = _samples(6000, 5)
    feasible, tight = 0, []
    for q in joints:
        b = np.asarray(bounds.distance(q)).ravel()
        real = checker.min_distance(q)
        if b.min() >= CLEARANCE:
            feasible += 1
            assert real >= CLEARANCE - 1e-9, q
            tight.append(real - b.min())
    # Neither vacuous nor everything-forbidden: the mechanical box has both kinds of configuration.
    assert 0.2 * len(joints) < feasible < 0.95 * len(joints)
    # And not needlessly far: where the bound is closest to the clearance it is within a few mm.
    assert np.percentile(tight, 10) < 0.005


def _body(link: str) -> str:
    if link == "trunk" or link.endswith("abad_link"):
        return "trunk"
    return f"{'front' if link.startswith('f') else 'hind'}_{'hip' if 'thigh' in link else 'knee'}"


def _body_pair(first: str, second: str) -> tuple[str, str]:
    """The pair of bodies of two links, in the order of ``CollisionConstraints.pairs``."""
    order = ("trunk", "front_hip", "front_knee", "hind_hip", "hind_knee")
    return tuple(sorted((_body(first), _body(second)), key=order.index))


@pytest.mark.parametrize("clearance", [CLEARANCE, 0.02])
def test_every_pair_is_at_least_its_bound_or_the_clearance_apart(clearance, bounds, checker):
    """Per pair of links: coal's distance >= min(bound of their bodies, clearance), where they do not overlap.

    At 20 mm too: which shapes and which slab of a round one count depends on the clearance
    (shapes farther apart in y than it are left out), which the 5 mm bound alone does not show.
    """
    bounds = bounds if clearance == CLEARANCE else CollisionConstraints(clearance=clearance)
    for q in _samples(800, 9):
        b = dict(zip(bounds.pairs, np.asarray(bounds.distance(q)).ravel(), strict=True))
        for (first, second), d in zip(checker.pairs, checker.distances(q), strict=True):
            pair = _body_pair(first, second)
            if d > 0 and pair in b:
                assert d >= min(b[pair], clearance) - 1e-9, (q, first, second)


def test_signed_distance_of_a_rounded_rectangle():
    """The signed distance from a section (a rectangle rounded by a radius) to points inside and outside,
    against the closed form: |max(|p| - h, 0)| + min(max(|p| - h), 0) - r in the rectangle's frame."""
    rng = np.random.default_rng(0)
    frames = {1: (0.0, 0.0, 0.0)}  # the joint's frame is the trunk's
    for _ in range(5):
        half, radius = rng.uniform(0.005, 0.05, 2), rng.uniform(0.0, 0.01)
        angle, centre = rng.uniform(-np.pi, np.pi), rng.uniform(-0.05, 0.05, 2)
        section = _Section(0, 1, tuple(centre), angle, tuple(half), radius, (0.0, 0.0))
        points = rng.uniform(-0.1, 0.1, (200, 2))
        c, s = np.cos(angle), np.sin(angle)
        d = points - centre
        local = np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]], axis=1)  # R(angle)' d
        excess = np.abs(local) - half
        expected = (np.linalg.norm(np.maximum(excess, 0.0), axis=1) + np.minimum(excess.max(axis=1), 0.0) - radius)
        got = [float(ca.evalf(CollisionConstraints._signed_distance(section, frames, (ca.DM(x), ca.DM(z)))))
               for x, z in points]
        assert (expected < 0).any() and (expected > 0).any()
        np.testing.assert_allclose(got, expected, rtol=0, atol=2e-6)  # the square root's guard, 1e-6


def test_bounds_between_legs_are_within_a_few_mm_of_coal(bounds, checker):
    """Front vs hind bodies closer than 20 mm: the bound lies at most 2.5 mm below coal's distance.

    Before the separating axes, a boot meeting another end-on was bounded 19 mm below its distance.
    """
    gaps: dict[tuple[str, str], list[float]] = {}
    for q in _samples(2500, 12):
        b = dict(zip(bounds.pairs, np.asarray(bounds.distance(q)).ravel(), strict=True))
        closest: dict[tuple[str, str], float] = {}
        for (first, second), d in zip(checker.pairs, checker.distances(q), strict=True):
            pair = _body_pair(first, second)
            closest[pair] = min(closest.get(pair, np.inf), d)
        for pair, d in closest.items():
            if pair[0] != "trunk" and 0 < d < 0.02:
                assert b[pair] <= d + 1e-9, (q, pair)
                gaps.setdefault(pair, []).append(d - b[pair])
    assert len(gaps) == 4 and min(len(g) for g in gaps.values()) >= 20
    assert max(max(g) for g in gaps.values()) < 0.0025, {pair: max(g) for pair, g in gaps.items()}


def test_collisions_are_negative_bounds_of_the_right_pair(bounds, checker):
    """Where coal finds two links overlapping, the bound of their two bodies is negative too."""
    seen = set()
    for q in _samples(600, 8):
        (a, b), distance = checker.closest_pair(q)
        if distance >= 0:
            continue
        pair = _body_pair(a, b)
        value = dict(zip(bounds.pairs, np.asarray(bounds.distance(q)).ravel(), strict=True))[pair]
        assert value < 0, (q, a, b)
        seen.add(pair)
    assert len(seen) >= 4


def test_derivatives_match_finite_differences():
    """The margins' Jacobian and Hessians against finite differences; the weighted Hessian
    (the Jacobian of the Jacobian) also against CasADi's forward-over-reverse Hessian, to
    rounding, the per-margin ones against the weighted one, and each pair's margin on its own
    against the whole set's."""
    problem = Problem(horizon=0.004)
    fns = build_ocp_functions(problem, compiled=False)
    rng = np.random.default_rng(6)
    h = 1e-6
    qs, ms = ca.SX.sym("q", 4), ca.SX.sym("mu", fns.nc)
    reference = ca.Function("reference", [qs, ms], [ca.hessian(ca.dot(ms, fns.collision_graph(qs)), qs)[0]])
    for q in _samples(10, 7):
        jac = np.asarray(fns.collision_jac(q)[1])
        fd = np.column_stack([(np.asarray(fns.collision(q + h * e)) - np.asarray(fns.collision(q - h * e))).ravel()
                              / (2 * h) for e in np.eye(4)])
        np.testing.assert_allclose(jac, fd, atol=1e-6)
        mu = rng.uniform(0, 1, fns.nc)
        upper = np.asarray(fns.collision_hess(q, mu)).ravel()
        rows, cols = zip(*[(i, j) for j in range(4) for i in range(j + 1)], strict=True)  # column-major
        hess = np.zeros((4, 4))
        hess[rows, cols] = hess[cols, rows] = upper
        fd = np.column_stack([(mu @ np.asarray(fns.collision_jac(q + h * e)[1]) - mu @ np.asarray(
            fns.collision_jac(q - h * e)[1])) / (2 * h) for e in np.eye(4)])
        np.testing.assert_allclose(hess, fd, atol=1e-4)
        exact = np.asarray(ca.densify(reference(q, mu)))
        np.testing.assert_allclose(hess, exact, rtol=0, atol=1e-10 * max(1.0, np.abs(exact).max()))
        # Each margin's Hessian (the IP keeps them to weigh by later multipliers): they add up
        # to the weighted one, and the first alone is the finite difference of its gradient.
        each = np.asarray(fns.collision_hessians(q))  # (10, nc)
        np.testing.assert_allclose(each @ mu, upper, rtol=1e-10, atol=1e-10)
        first = np.zeros((4, 4))
        first[rows, cols] = first[cols, rows] = each[:, 0]
        fd = np.column_stack([(np.asarray(fns.collision_jac(q + h * e)[1])[0] - np.asarray(
            fns.collision_jac(q - h * e)[1])[0]) / (2 * h) for e in np.eye(4)])
        np.testing.assert_allclose(first, fd, atol=1e-4)
        # Each pair's margin on its own (the IP evaluates the pairs it needs): its value and
        # gradient are those of the whole set's.
        margins, jacobian = (np.asarray(out) for out in fns.collision_jac(q))
        for j in range(fns.nc):
            assert float(fns.pair_margins[j](q)) == pytest.approx(margins[j, 0], abs=1e-12)
            value, gradient = (np.asarray(out) for out in fns.pair_margin_jacs[j](q))
            assert value.item() == pytest.approx(margins[j, 0], abs=1e-12)
            np.testing.assert_allclose(gradient.ravel(), jacobian[j], rtol=0, atol=1e-12)


def test_optimum_stops_at_the_clearance(checker):
    """Asked to bring the boots together, the optimizer stops them at the clearance."""
    start, target = standing_state(), standing_state()
    start[2:6] = (1.067, -1.147, 0.667, -1.547)  # 54 mm apart
    target[2:6] = (1.283, -0.823, 0.583, -1.523)  # front boot 16 mm into the hind boot
    base = Problem(horizon=0.06, x0=start, x_des=target)
    free = dataclasses.replace(base, limits=dataclasses.replace(base.limits, self_collision_clearance=None))
    unconstrained = solve_shooting(free, compiled=False)
    constrained = solve_shooting(base, compiled=False)
    assert unconstrained.converged and constrained.converged, constrained.status
    assert min(checker.min_distance(x[2:6]) for x in unconstrained.xs) < 0  # it would collide
    real = [checker.min_distance(x[2:6]) for x in constrained.xs]
    assert min(real) >= CLEARANCE - 1e-6
    margins = np.asarray(build_ocp_functions(base, compiled=False).collision.map(base.N)(constrained.xs[1:, 2:6].T))
    assert margins.min() == pytest.approx(0.0, abs=1e-6)  # active: it stops at the clearance
    assert constrained.cost > unconstrained.cost


def test_fatrop_agrees_with_ipopt_on_the_constraint():
    """FATROP, on the drop where the constraint is active, finds Ipopt's optimum."""
    start, target = standing_state(), standing_state()
    start[2:6] = (1.067, -1.147, 0.667, -1.547)
    target[2:6] = (1.283, -0.823, 0.583, -1.523)
    problem = Problem(horizon=0.06, x0=start, x_des=target)
    ipopt = solve_shooting(problem, compiled=False)
    fatrop = solve_shooting(problem, ShootingOptions(backend="fatrop"), compiled=False)
    assert fatrop.converged, fatrop.status
    assert fatrop.cost == pytest.approx(ipopt.cost, rel=1e-5)
    assert fatrop.min_link_distance >= CLEARANCE - 1e-6


def test_colliding_initial_state_is_refused():
    x0 = standing_state()
    x0[2:6] = (0.78, -1.58, -1.0, -0.3)  # front thigh through the hind shank
    with pytest.raises(SolverError, match="initial joint angles violate the self-collision"):
        solve_shooting(Problem(horizon=0.004, x0=x0), compiled=False)


def test_errors(tmp_path):
    with pytest.raises(ModelError, match="clearance"):
        CollisionConstraints(clearance=-1.0)
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'>")
    with pytest.raises(ModelError, match=r"bad\.urdf"):
        CollisionConstraints(bad)
    problem = Problem(horizon=0.004)
    with pytest.raises(ProblemError, match="self_collision_clearance"):
        Limits(problem.limits.joint_lower, problem.limits.joint_upper, problem.limits.torque,
               self_collision_clearance=float("nan"))


def test_ddp_barrier_agrees_with_ipopt(checker):
    """The DDP's log barrier on the margins reaches Ipopt's optimum where the constraint is active."""
    from cheetah_ocp.ddp import solve_ddp

    start, target = standing_state(), standing_state()
    start[2:6] = (1.067, -1.147, 0.667, -1.547)
    target[2:6] = (1.283, -0.823, 0.583, -1.523)
    problem = Problem(horizon=0.06, x0=start, x_des=target)
    ipopt = solve_shooting(problem, compiled=False)
    ddp = solve_ddp(problem, compiled=False)
    assert ddp.converged, ddp.status
    assert ddp.cost == pytest.approx(ipopt.cost, rel=1e-4)
    assert ddp.min_link_distance >= CLEARANCE - 1e-5
    np.testing.assert_allclose(ddp.xs[:, 2:6], ipopt.xs[:, 2:6], atol=1e-3)


def test_ddp_refuses_a_colliding_guess_unless_it_repairs_it():
    from cheetah_ocp.ddp import DDPOptions, solve_ddp

    problem = Problem(horizon=0.004)
    xs, us = problem.cold_start_guess()
    xs[:, 2:6] = (0.78, -1.58, -1.0, -0.3)  # front thigh through the hind shank
    with pytest.raises(SolverError, match="self-collision"):
        solve_ddp(problem, DDPOptions(repair_depth=None), guess=(xs, us), compiled=False)
    solution = solve_ddp(problem, guess=(xs, us), compiled=False)  # the colliding nodes moved toward x0
    assert solution.converged and solution.stats["repaired_nodes"] == 4
    assert solution.min_link_distance >= CLEARANCE - 1e-5
