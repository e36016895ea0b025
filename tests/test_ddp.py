"""Multiple-shooting DDP: agreement with Ipopt, the joint barrier, its derivatives, honest reports."""

import dataclasses
import itertools
import json

import numpy as np
import pytest

from cheetah_ocp.ddp import (
    DDPOptions,
    _DDPSolver,
    joint_barrier,
    relaxed_log_barrier,
    solve_ddp,
)
from cheetah_ocp.exceptions import SolverError
from cheetah_ocp.ocp_functions import build_ocp_functions
from cheetah_ocp.problem import Limits, Problem, standing_state
from cheetah_ocp.riccati import riccati_stage
from cheetah_ocp.shooting import ShootingNLP, solve_shooting


@pytest.fixture(scope="module")
def problem(planar_model):
    """A 0.1 s drop from 90 deg at dt 5 ms (N = 20): the torques saturate, joints reach bounds.

    In the collision-free box: the joint limits alone (the self-collision barrier is
    tested in ``test_collision_constraints.py``)."""
    return Problem(model=planar_model, horizon=0.1, dt=0.005,
                   limits=Limits.for_model(planar_model, "collision_free")).with_initial_pitch(np.deg2rad(90.0))


@pytest.fixture(scope="module")
def functions(problem):
    return build_ocp_functions(problem, compiled=False)


@pytest.fixture(scope="module")
def ipopt(problem):
    return solve_shooting(problem, compiled=False)


@pytest.fixture(scope="module")
def ddp(problem, functions):
    return solve_ddp(problem, functions=functions, compiled=False)


def _solver(problem, functions, **options):
    return _DDPSolver(problem, functions, DDPOptions(**options), compiled=False)


def _rollout(functions, x0, us):
    xs = [np.asarray(x0, float)]
    for u in us:
        xs.append(np.asarray(functions.step(xs[-1], u)).ravel())
    return np.array(xs)


def _stopping_rule_met(solution):
    stats, options = solution.stats, DDPOptions()
    return (stats["mu"] == options.mu_final and stats["max_gap"] <= options.defect_tol
            and abs(stats["expected_decrease"]) <= options.tol * (1.0 + abs(stats["merit"])))


@pytest.mark.parametrize("hessian", ["gauss_newton", "exact"])
def test_ddp_agrees_with_ipopt(problem, functions, ipopt, hessian, task_cost):
    assert ipopt.converged
    solution = solve_ddp(problem, DDPOptions(hessian=hessian), functions=functions, compiled=False)
    assert solution.converged and solution.status == "converged" and solution.solver == "ddp"
    assert _stopping_rule_met(solution)
    assert solution.cost == pytest.approx(task_cost(problem, solution.xs, solution.us))  # barrier excluded
    assert solution.cost == pytest.approx(ipopt.cost, rel=1e-6)
    assert np.abs(solution.xs - ipopt.xs).max() < 0.03  # rad, rad/s
    assert np.abs(solution.us - ipopt.us).max() < 0.01 * problem.limits.torque.max()
    assert abs(solution.final_pitch - ipopt.final_pitch) < np.deg2rad(0.1)
    assert solution.max_constraint_violation < 1e-6
    assert np.all(np.abs(solution.us) <= problem.limits.torque)  # each pair's own limit
    json.dumps(solution.stats)
    assert {"derivatives", "backward", "forward", "model"} <= set(solution.stats["timings_s"])


def test_barrier_keeps_joints_inside(planar_model):
    """A desired front knee 0.3 rad beyond its upper bound: the optimum presses on the bound, not past it."""
    base = Problem(model=planar_model, horizon=0.1, dt=0.005,
                   limits=Limits.for_model(planar_model, "collision_free"))  # joint limits alone
    upper = base.limits.joint_upper[1]
    x_des = standing_state()
    x_des[3] = upper + 0.3
    boxed = dataclasses.replace(base, x_des=x_des)
    wide = dataclasses.replace(boxed, limits=Limits(joint_lower=planar_model.joint_lower,  # the mechanical range
                                                    joint_upper=planar_model.joint_upper,
                                                    torque=base.limits.torque))
    functions = build_ocp_functions(boxed, compiled=False)
    free = solve_ddp(wide, functions=functions, compiled=False)
    assert free.converged and free.xs[:, 3].max() > upper + 0.1  # unconstrained, it would cross

    solution = solve_ddp(boxed, functions=functions, compiled=False)
    assert solution.converged
    knee = solution.xs[:, 3]
    assert knee.max() <= upper + 1e-6
    assert knee[-1] >= upper - 1e-3  # pressed against the bound at the end
    assert solution.joint_limit_margin() > -1e-6
    reference = solve_shooting(boxed, compiled=False)
    assert solution.cost == pytest.approx(reference.cost, rel=1e-6)


def test_step_derivatives_match_finite_differences(problem, functions):
    """The mapped Jacobians and curvature the backward pass reads, layout included."""
    rng = np.random.default_rng(1)
    N = problem.N
    xs = problem.x0 + 0.2 * rng.standard_normal((N + 1, 10))
    us = 5.0 * rng.standard_normal((N, 4))
    lam = rng.standard_normal((N, 10))
    it = _solver(problem, functions, hessian="exact").linearise(xs, us, lam)

    def step(z):
        return np.asarray(functions.step(z[:10], z[10:])).ravel()

    def jac_t_lam(z, lam_k):
        return np.asarray(functions.step_jac(z[:10], z[10:])[1]).T @ lam_k

    rows, cols = np.triu_indices(14)
    order = np.lexsort((rows, cols))
    h = 1e-6
    for k in (0, N // 2, N - 1):
        z = np.concatenate([xs[k], us[k]])
        np.testing.assert_allclose(it.gaps[k], step(z) - xs[k + 1], atol=1e-12)
        fd_jac = np.column_stack([(step(z + h * e) - step(z - h * e)) / (2 * h) for e in np.eye(14)])
        np.testing.assert_allclose(it.jac_t[k].T, fd_jac, rtol=1e-5, atol=1e-7)
        fd_hess = np.column_stack([(jac_t_lam(z + h * e, lam[k]) - jac_t_lam(z - h * e, lam[k])) / (2 * h)
                                   for e in np.eye(14)])
        hess = np.zeros((14, 14))
        hess[rows[order], cols[order]] = it.hess[k]
        hess = hess + np.triu(hess, 1).T
        np.testing.assert_allclose(hess, 0.5 * (fd_hess + fd_hess.T), rtol=1e-4, atol=1e-6)


def test_relaxed_barrier_is_c2_and_its_derivatives_are_right():
    delta, h = 1e-2, 1e-7
    d = np.array([-0.3, -1e-3, 0.5 * delta, delta, 2 * delta, 0.4, 1.7])
    value, grad, hess = relaxed_log_barrier(d, delta)
    np.testing.assert_allclose(value[d >= delta], -np.log(d[d >= delta]))
    fd_grad = (relaxed_log_barrier(d + h, delta)[0] - relaxed_log_barrier(d - h, delta)[0]) / (2 * h)
    fd_hess = (relaxed_log_barrier(d + h, delta)[1] - relaxed_log_barrier(d - h, delta)[1]) / (2 * h)
    np.testing.assert_allclose(grad, fd_grad, rtol=1e-6)
    np.testing.assert_allclose(hess, fd_hess, rtol=1e-5)
    left = relaxed_log_barrier(np.array([delta * (1 - 1e-9)]), delta)
    right = relaxed_log_barrier(np.array([delta * (1 + 1e-9)]), delta)
    for a, b in zip(left, right, strict=True):  # value, slope and curvature continuous at delta
        assert a[0] == pytest.approx(b[0], rel=1e-6)


def test_joint_barrier_derivatives(problem):
    rng = np.random.default_rng(2)
    lim = problem.limits
    xs = problem.x0 + np.zeros((problem.N + 1, 10))
    xs[:, 2:6] = rng.uniform(lim.joint_lower - 0.01, lim.joint_upper + 0.01, (problem.N + 1, 4))
    mu, delta, h = 1e-2, 1e-3, 1e-7
    _, grad, hess = joint_barrier(problem, xs, mu, delta)
    for k, j in [(0, 0), (problem.N // 2, 1), (problem.N, 3), (3, 2)]:
        plus, minus = xs.copy(), xs.copy()
        plus[k, 2 + j] += h
        minus[k, 2 + j] -= h
        value_p, grad_p, _ = joint_barrier(problem, plus, mu, delta)
        value_m, grad_m, _ = joint_barrier(problem, minus, mu, delta)
        assert grad[k, j] == pytest.approx((value_p - value_m) / (2 * h), rel=1e-5, abs=1e-9)
        assert hess[k, j] == pytest.approx((grad_p[k, j] - grad_m[k, j]) / (2 * h), rel=1e-5, abs=1e-9)
        others = np.ones_like(grad, dtype=bool)
        others[k, j] = False
        np.testing.assert_allclose(grad_p[others], grad[others])  # separable: only its own entry moves


@pytest.mark.parametrize("hessian", ["gauss_newton", "exact"])
def test_lq_model_predicts_the_rollout(problem, functions, hessian):
    """The model's slope along the step is the merit's slope along the nonlinear rollout."""
    rng = np.random.default_rng(3)
    us = rng.uniform(-2.0, 2.0, (problem.N, 4))
    xs = _rollout(functions, problem.x0, us)
    solver = _solver(problem, functions, hessian=hessian)
    lam = rng.standard_normal((problem.N, 10))
    it = solver.linearise(xs, us, lam)
    mu = 1e-2
    policy = solver.backward(it, mu, 1e-6, curvature=True)
    assert policy is not None
    g1, _ = solver.model(it, policy)
    assert g1 < 0
    merit = solver.merit(it.xs, it.task, mu)
    slopes = []
    for alpha in (1e-3, 1e-4):
        xs_try, us_try = solver.rollout(it, policy, alpha)
        slopes.append((solver.merit(xs_try, functions.cost(xs_try, us_try), mu) - merit) / alpha)
    assert abs(slopes[1] - g1) <= 1e-3 * abs(g1)
    assert abs(slopes[1] - g1) < abs(slopes[0] - g1)  # the error shrinks with alpha


def _box_qp_by_enumeration(H, g, lower, upper):
    """The box QP's minimiser, from the KKT point of the one active set that has one."""
    best, best_value = None, np.inf
    for assignment in itertools.product((-1, 0, 1), repeat=len(g)):
        a = np.array(assignment)
        x = np.where(a < 0, lower, np.where(a > 0, upper, 0.0))
        free = a == 0
        if free.any():
            x[free] = np.linalg.solve(H[np.ix_(free, free)], -(g[free] + H[np.ix_(free, ~free)] @ x[~free]))
        if np.all(x >= lower - 1e-12) and np.all(x <= upper + 1e-12):
            value = 0.5 * x @ H @ x + g @ x
            if value < best_value:
                best, best_value = x, value
    return best


def test_box_qp_feedforward_and_clamped_feedback():
    """The backward stage's feedforward solves its box QP; clamped torques get no feedback."""
    nx, nu = 10, 4
    stage = riccati_stage(nx, nu, DDPOptions().box_qp_iter)
    rng = np.random.default_rng(4)
    rows, cols = np.triu_indices(14)
    order = np.lexsort((rows, cols))
    for _ in range(20):
        A = rng.standard_normal((14, 14))
        Qzz = A @ A.T + 0.1 * np.eye(14)
        Qz = 3.0 * rng.standard_normal(14)
        lower = -rng.uniform(0.1, 1.0, nu)
        upper = rng.uniform(0.1, 1.0, nu)
        V = np.zeros(nx + nx * nx)  # no future: Q is the stage's own quadratic
        out = stage(V, np.zeros((nx, 14)), np.zeros(nx), Qz, np.zeros(14), Qzz[rows[order], cols[order]],
                    np.concatenate([lower, upper]), 0.0)
        k, K = np.asarray(out[1]).ravel(), np.asarray(out[2])
        Quu, Qux, Qu = Qzz[nx:, nx:], Qzz[nx:, :nx], Qz[nx:]
        expected = _box_qp_by_enumeration(Quu, Qu, lower, upper)
        np.testing.assert_allclose(k, expected, atol=1e-9)
        grad = Qu + Quu @ k
        clamped = ((k <= lower) & (grad > 0)) | ((k >= upper) & (grad < 0))
        np.testing.assert_array_equal(K[clamped], 0.0)
        free = ~clamped
        np.testing.assert_allclose(K[free], -np.linalg.solve(Quu[np.ix_(free, free)], Qux[free]), atol=1e-9)
        assert float(out[3][1]) < 1e-9


def test_bad_start_is_reported_honestly(problem, functions, ipopt):
    rng = np.random.default_rng(5)
    xs = problem.x0 + rng.standard_normal((problem.N + 1, 10)) * np.r_[1, 10, 1, 1, 1, 1, 10, 10, 10, 10]
    us = 1e3 * rng.standard_normal((problem.N, 4))
    short = solve_ddp(problem, DDPOptions(max_iter=2), guess=(xs, us), functions=functions, compiled=False)
    assert not short.converged and short.status == "max_iter" and short.iterations == 2
    assert not _stopping_rule_met(short)
    for hessian in ("gauss_newton", "exact"):
        solution = solve_ddp(problem, DDPOptions(hessian=hessian, max_iter=300), guess=(xs, us),
                             functions=functions, compiled=False)
        assert solution.converged and _stopping_rule_met(solution) and solution.status == "converged"
        assert solution.max_constraint_violation < 1e-6
        assert solution.cost == pytest.approx(ipopt.cost, rel=1e-6)  # measured 55 and 50 iterations


def test_warm_starts(problem, functions, ipopt, ddp):
    from_ipopt = solve_ddp(problem, guess=(ipopt.xs, ipopt.us), functions=functions, compiled=False)
    assert from_ipopt.converged and from_ipopt.iterations <= 15
    assert from_ipopt.cost == pytest.approx(ipopt.cost, rel=1e-6)

    neighbour = solve_ddp(problem.with_initial_pitch(np.deg2rad(85.0)), functions=functions, compiled=False)
    warm = solve_ddp(problem, guess=(neighbour.xs, neighbour.us), functions=functions, compiled=False)
    assert warm.converged and warm.xs[0] == pytest.approx(problem.x0)
    assert warm.cost == pytest.approx(ddp.cost, rel=1e-6)
    assert warm.iterations < ddp.iterations


@pytest.mark.parametrize(("options", "message"), [
    ({"hessian": "newton"}, "unknown hessian"),
    ({"mu_final": 1.0}, "mu_final <= mu_init"),
    ({"mu_warm": float("nan")}, "mu_warm must be a positive finite number"),
    ({"reg_init": float("nan")}, "reg_init must be a positive finite number"),  # it looped forever
    ({"reg_init": 0.0}, "reg_init must be a positive finite number"),
    ({"reg_factor": 1.0}, "reg_factor > 1"),
    ({"reg_min": 1e7}, "reg_min <= reg_max"),
    ({"alpha_min": 0.0}, "alpha_min must be a positive finite number"),
    ({"tol": float("nan")}, r"tol must be a number in \(0, 0.01\]"),
    ({"mu_kappa": -1.0}, "mu_kappa must be a positive finite number"),
    ({"max_iter": float("nan")}, "max_iter must be an integer >= 0"),
    ({"box_qp_iter": -1}, "box_qp_iter must be an integer >= 0"),
    ({"threads": 0}, "threads must be an integer from 1 to 256"),
    ({"reg_factor": float("inf")}, "reg_factor must be a positive finite number"),
    ({"reg_min": True}, "reg_min must be a positive finite number"),
    ({"accept_increase": True}, "accept_increase must be a finite number >= 0"),
    ({"verbose": "x"}, "verbose must be True or False"),
])
def test_bad_options_are_refused(options, message):
    with pytest.raises(SolverError, match=message):
        DDPOptions(**options)


def test_a_bound_push_of_half_a_joint_range_is_refused(problem, functions):
    with pytest.raises(SolverError, match="bound_push 10 rad must be below half the narrowest joint range"):
        solve_ddp(problem, DDPOptions(bound_push=10), guess=problem.cold_start_guess(), functions=functions,
                  compiled=False)


def test_functions_of_another_problem_are_refused(problem, functions):
    """The stage functions of a problem with other weights would solve and report another cost: refused."""
    heavier = dataclasses.replace(problem, weights=dataclasses.replace(problem.weights, Q=10 * problem.weights.Q))
    assert heavier.fingerprint() != problem.fingerprint()
    for other in (heavier, dataclasses.replace(problem, limits=Limits.for_model(problem.model))):  # + clearance
        with pytest.raises(SolverError, match="functions were built for another problem"):
            solve_ddp(other, functions=functions, compiled=False)
        with pytest.raises(SolverError, match="functions were built for another problem"):
            ShootingNLP(other, functions=functions)
    # the horizon, the joint box and x0 are not in the stage functions
    longer = dataclasses.replace(problem, horizon=2 * problem.horizon, limits=dataclasses.replace(
        problem.limits, joint_upper=problem.limits.joint_upper - 0.1)).with_initial_pitch(1.0)
    assert solve_ddp(longer, DDPOptions(max_iter=1), functions=functions, compiled=False).iterations == 1
