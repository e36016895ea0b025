"""The Riccati interior point: Ipopt's optima, first-order optimality, the three Hessians, warm starts,
honest reports, input checks and the command line.

Every problem here has dt = 1 ms, so one compiled stage library (cached in
``~/.cache/cheetah_ocp``; building it, the collision and the sweep libraries took a first run
80 s on 2 cores) serves them all, and most are short (N = 50 or 60, a few N = 4): each
solve takes a fraction of a second once compiled. The feasibility step's test solves three
full-size drops (N = 500, a few seconds), as the line-search failure it rescues happens
there. The tolerances were set about 10x looser than the differences measured on this
machine (quoted next to each).
"""

import dataclasses
import json

import casadi as ca
import numpy as np
import pytest

from cheetah_ocp.collision import CLEARANCE
from cheetah_ocp.exceptions import SolverError
from cheetah_ocp.interior_point import (
    InteriorPointOptions,
    _Filter,
    _margin_lipschitz,
    _midpoint_derivatives,
    _Point,
    _Screen,
    _solver,
    solve_interior_point,
)
from cheetah_ocp.ocp_functions import build_ocp_functions, ocp_functions, upper_triangle
from cheetah_ocp.problem import JOINT_ANGLES, Limits, Problem, standing_state
from cheetah_ocp.shooting import ShootingOptions, solve_shooting
from cheetah_ocp.solve import main

TOL = InteriorPointOptions().tol
PITCH = 0  # state index of the pitch
ANGLES = [0, 2, 3, 4, 5]  # pitch and joint angles [rad]
RATES = [1, 6, 7, 8, 9]  # their rates [rad/s]


def _boxed(model, pitch_deg: float) -> Problem:
    """A 50 ms drop at dt 1 ms (N = 50) in the collision-free box (no self-collision constraint)."""
    return Problem(model=model, horizon=0.05, dt=1e-3,
                   limits=Limits.for_model(model, "collision_free")).with_initial_pitch(np.deg2rad(pitch_deg))


def _boots_problem(model) -> Problem:
    """An optimum asked to push a boot into the other (``test_collision_constraints``): N = 60,
    the mechanical box with the self-collision constraint, which is active at the optimum."""
    start, target = standing_state(), standing_state()
    start[2:6] = (1.067, -1.147, 0.667, -1.547)  # 54 mm apart
    target[2:6] = (1.283, -0.823, 0.583, -1.523)  # front boot 16 mm into the hind boot
    return Problem(model=model, horizon=0.06, dt=1e-3, x0=start, x_des=target)


@pytest.fixture(scope="module")
def boxed(planar_model):
    """+90 deg: the front hip torque saturates and joints reach their bounds."""
    return _boxed(planar_model, 90.0)


@pytest.fixture(scope="module")
def easy(planar_model):
    """+30 deg: no torque or joint bound is active at the optimum (checked where used)."""
    return _boxed(planar_model, 30.0)


@pytest.fixture(scope="module")
def boots(planar_model):
    return _boots_problem(planar_model)


@pytest.fixture(scope="module")
def problems(boxed, easy, boots):
    return {"boxed": boxed, "easy": easy, "boots": boots}


@pytest.fixture(scope="module")
def ip(problems):
    """The default (midpoint curvature) solve of each problem."""
    return {name: solve_interior_point(problem) for name, problem in problems.items()}


@pytest.fixture(scope="module")
def functions(problems):
    """Stage functions in CasADi's virtual machine: independent of the solver's compiled library."""
    return {name: build_ocp_functions(problem, compiled=False) for name, problem in problems.items()}


def _rollout(fns, x0: np.ndarray, us: np.ndarray) -> np.ndarray:
    xs = [np.asarray(x0, float)]
    for u in us:
        xs.append(np.asarray(fns.step(xs[-1], u)).ravel())
    return np.array(xs)


def _reduced_gradient(problem: Problem, fns, us: np.ndarray) -> np.ndarray:
    """dJ/du (N, 4) of the cost of the torques rolled out from x0 (adjoint recursion)."""
    w, dt = problem.weights, problem.dt
    xs = _rollout(fns, problem.x0, us)
    lam = 2.0 * w.Qf * (xs[-1] - problem.x_des)
    grad = np.zeros_like(us)
    for k in range(problem.N - 1, -1, -1):
        jac = np.asarray(fns.step_jac(xs[k], us[k])[1])  # (10, 14)
        grad[k] = 2.0 * dt * w.R * us[k] + jac[:, 10:].T @ lam
        lam = 2.0 * dt * w.Q * (xs[k] - problem.x_des) + jac[:, :10].T @ lam
    return grad


def _assert_within_limits(solution) -> None:
    lim = solution.problem.limits
    assert np.all(np.abs(solution.us) <= lim.torque + 1e-6)
    assert np.all(solution.xs[:, JOINT_ANGLES] >= lim.joint_lower - 1e-6)
    assert np.all(solution.xs[:, JOINT_ANGLES] <= lim.joint_upper + 1e-6)


def _margins(fns, xs: np.ndarray) -> np.ndarray:
    """Self-collision margins (nc, N) of nodes 1..N [m], >= 0 when feasible."""
    return np.asarray(fns.collision.map(len(xs) - 1)(xs[1:, JOINT_ANGLES].T))


# --- 1. agreement with Ipopt ---------------------------------------------------------------------

def test_agrees_with_ipopt_in_the_collision_free_box(boxed, ip):
    ipopt = solve_shooting(boxed)
    solution = ip["boxed"]
    assert ipopt.converged
    assert solution.converged and solution.status == "converged" and solution.solver == "ip"
    # The bounds are active: the front hip torque saturates (to within the slack the last
    # barrier weight leaves: 1.2e-3 N m, Ipopt's 1.0e-3), joints reach their bounds.
    assert np.abs(solution.us[:, 0]).max() > boxed.limits.torque[0] - 5e-3
    assert solution.joint_limit_margin() < 1e-6
    # Measured: cost rel 5.0e-9; pitch and joint angles 2.2e-6 rad, rates 2.5e-4 rad/s,
    # torques 0.014 N m (the saturating front hip; at most 6e-3 elsewhere).
    assert solution.cost == pytest.approx(ipopt.cost, rel=5e-8)
    np.testing.assert_allclose(solution.xs[:, ANGLES], ipopt.xs[:, ANGLES], atol=3e-5)
    np.testing.assert_allclose(solution.xs[:, RATES], ipopt.xs[:, RATES], atol=3e-3)
    np.testing.assert_allclose(solution.us, ipopt.us, atol=0.15)
    _assert_within_limits(solution)
    assert solution.joint_limit_margin() >= -1e-6
    json.dumps(solution.stats)


def test_agrees_with_ipopt_where_the_self_collision_constraint_is_active(boots, ip, functions):
    # Ipopt relaxes the bounds of its constraints by bound_relax_factor (1e-8): by default
    # its margins end at -9.9e-9 m, which at their multiplier (1153) buys the 1.2e-5 of
    # cost (rel 1.3e-7) that it was measured below the IP. Without the relaxation the two
    # optima agree to rel 7.5e-9.
    ipopt = solve_shooting(boots, ShootingOptions(extra={"bound_relax_factor": 0.0}))
    solution = ip["boots"]
    assert ipopt.converged
    assert solution.converged and solution.status == "converged" and solution.solver == "ip"
    # Measured: rel 7.5e-9; pitch and joint angles 1.6e-7 rad, rates 1.6e-5 rad/s, torques 6.4e-4 N m.
    assert solution.cost == pytest.approx(ipopt.cost, rel=1e-7)
    np.testing.assert_allclose(solution.xs[:, ANGLES], ipopt.xs[:, ANGLES], atol=2e-6)
    np.testing.assert_allclose(solution.xs[:, RATES], ipopt.xs[:, RATES], atol=2e-4)
    np.testing.assert_allclose(solution.us, ipopt.us, atol=7e-3)
    _assert_within_limits(solution)
    margins = _margins(functions["boots"], solution.xs)
    assert margins.min() >= -1e-8  # the IP's slacks keep c >= 0 up to the primal error (measured 8e-10)
    assert margins.min() == pytest.approx(0.0, abs=1e-6)  # active: it stops at the clearance
    assert solution.min_link_distance >= CLEARANCE - 1e-5  # coal, on the URDF's geometry

    # Without the constraint the same problem would push the boots into each other.
    free = dataclasses.replace(boots, limits=dataclasses.replace(boots.limits, self_collision_clearance=None))
    unconstrained = solve_interior_point(free)
    assert unconstrained.converged
    assert unconstrained.min_link_distance < 0  # measured -20 mm (links overlap)
    assert unconstrained.cost < solution.cost  # measured 69.17 against 96.47


# --- 2. first-order optimality -------------------------------------------------------------------

@pytest.mark.parametrize("name", ["boxed", "easy", "boots"])
def test_reported_kkt_errors_and_an_independent_check(name, problems, ip, functions, task_cost):
    problem, solution, fns = problems[name], ip[name], functions[name]
    assert solution.converged
    stats = solution.stats
    # The stopping rule scales stationarity and complementarity by max(1, mean |multiplier| / 100);
    # measured here: stationarity <= 3.5e-10, primal <= 6.9e-9, complementarity <= 3.8e-9, mu <= 2.5e-9.
    assert stats["primal"] <= TOL
    assert stats["stationarity"] <= TOL and stats["complementarity"] <= TOL
    assert 0 < stats["mu"] < TOL
    # Independently: the dynamics gaps through the (uncompiled) RK4 step, the initial state, the cost.
    x_next = np.asarray(fns.step.map(problem.N)(solution.xs[:-1].T, solution.us.T)).T
    assert np.abs(x_next - solution.xs[1:]).max() < 1e-8  # measured <= 6.9e-9
    np.testing.assert_array_equal(solution.xs[0], problem.x0)
    assert solution.max_constraint_violation < 1e-6
    assert solution.cost == pytest.approx(task_cost(problem, solution.xs, solution.us), rel=1e-12)
    assert solution.resimulation_gap_deg < 1e-6  # numeric Pinocchio at dt / 4: the discretisation included
    if problem.limits.self_collision_clearance is not None:
        assert _margins(fns, solution.xs).min() >= -1e-8


def test_reduced_gradient_vanishes_where_no_bound_is_active(easy, ip, functions, task_cost):
    """At +30 deg nothing is active: the torques must zero the gradient of the rolled-out cost."""
    solution, fns = ip["easy"], functions["easy"]
    lim = easy.limits
    assert np.abs(solution.us).max(axis=0).max() < 0.9 * lim.torque.min()  # measured: 22 of >= 36 N m
    assert solution.joint_limit_margin() > 0.1  # measured 0.18 rad
    grad = _reduced_gradient(easy, fns, solution.us)
    reference = _reduced_gradient(easy, fns, np.zeros_like(solution.us))
    # Measured: 2.1e-7 at the optimum against 2.0 at zero torques.
    assert np.abs(reference).max() > 1.0
    assert np.abs(grad).max() < 2e-6
    # And it is a minimum: perturbed torques, rolled out (feasible by construction), cost more.
    rng = np.random.default_rng(0)
    base = task_cost(easy, _rollout(fns, easy.x0, solution.us), solution.us)
    for _ in range(5):
        us = solution.us + 0.05 * rng.standard_normal(solution.us.shape)
        assert task_cost(easy, _rollout(fns, easy.x0, us), us) > base


# --- 3. the other Hessians ------------------------------------------------------------------

# Measured rel difference to the default (midpoint curvature) optimum: exact: easy 1.1e-11
# (8 iterations), boxed 7.3e-9 (17), boots 4.5e-13 (22); Gauss-Newton: easy 4.1e-10 (15),
# boxed 8.9e-11 (22), boots 4.8e-10 (24).
@pytest.mark.parametrize("hessian", ["exact", "gauss_newton"])
@pytest.mark.parametrize(("name", "rel"), [("easy", 5e-9), ("boxed", 1e-7), ("boots", 5e-9)])
def test_other_hessians_reach_the_same_optimum(hessian, name, rel, problems, ip):
    solution = solve_interior_point(problems[name], InteriorPointOptions(hessian=hessian, max_iter=100))
    assert solution.converged, solution.status
    assert solution.stats["hessian"] == hessian
    assert solution.cost == pytest.approx(ip[name].cost, rel=rel)
    assert solution.max_constraint_violation < 1e-6
    _assert_within_limits(solution)


def test_midpoint_derivatives_are_rk4s_step_and_adjoint_and_the_midpoint_steps_jacobian_and_curvature(
        boxed, functions):
    """The fused stage Function (compiled, as the solver uses it): its step and its adjoint
    ``(dF/dz)' nu`` are RK4's (``step_jac``, uncompiled); its Jacobian and curvature (by the
    chain rule through the midpoint) are CasADi's of the composed midpoint step F_mid to rounding,
    and its finite-difference derivatives; the Jacobian differs from RK4's."""
    fns = functions["boxed"]
    fused = _midpoint_derivatives(boxed, ocp_functions(boxed), compiled=True)
    f, dt = fns.dynamics.f, boxed.dt
    rows, cols = upper_triangle(14)
    rng = np.random.default_rng(3)
    xs, us, ws = ca.SX.sym("x", 10), ca.SX.sym("u", 4), ca.SX.sym("w", 10)
    zs = ca.vertcat(xs, us)
    composed = xs + dt * f(xs + 0.5 * dt * f(xs, us), us)
    symbolic = ca.Function("composed", [xs, us, ws], [ca.jacobian(composed, zs),
                                                      ca.hessian(ca.dot(ws, composed), zs)[0]])

    def midpoint(z):
        xz, uz = z[:10], z[10:]
        return xz + dt * np.asarray(f(xz + 0.5 * dt * np.asarray(f(xz, uz)).ravel(), uz)).ravel()

    for _ in range(3):
        x = boxed.x0 + rng.normal(scale=[0.3, 2.0, 0.3, 0.3, 0.3, 0.3, 5.0, 5.0, 5.0, 5.0])
        u, lam = rng.uniform(-30.0, 30.0, 4), rng.normal(size=10)
        x_next, jac, adjoint, upper = (np.asarray(out) for out in fused(x, u, lam))
        exact_jac, exact_hess = (np.asarray(ca.densify(out)) for out in symbolic(x, u, lam))
        np.testing.assert_allclose(jac, exact_jac, rtol=0, atol=1e-12 * np.abs(exact_jac).max())
        np.testing.assert_allclose(upper.ravel(), exact_hess[rows, cols], rtol=0,
                                   atol=1e-12 * np.abs(exact_hess).max())
        ref_next, ref_jac = (np.asarray(out) for out in fns.step_jac(x, u))
        np.testing.assert_allclose(x_next, ref_next, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(adjoint.ravel(), ref_jac.T @ lam, rtol=1e-10, atol=1e-10)
        z, h = np.concatenate([x, u]), 1e-5
        fd_jac = np.column_stack([(midpoint(z + h * e) - midpoint(z - h * e)) / (2 * h) for e in np.eye(14)])
        np.testing.assert_allclose(jac, fd_jac, rtol=1e-6, atol=1e-8)
        # RK4's Jacobian differs by O(dt^3): measured 3e-6 to 3e-5 of its largest entry.
        gap = np.abs(jac - ref_jac).max()
        assert 1e-9 < gap < 1e-3 * np.abs(ref_jac).max()

        def phi(z, lam=lam):
            return float(lam @ midpoint(z))

        h = 1e-4
        hess = np.zeros((14, 14))
        for i in range(14):
            for j in range(i, 14):
                ei, ej = h * np.eye(14)[i], h * np.eye(14)[j]
                hess[i, j] = (phi(z + ei + ej) - phi(z + ei - ej) - phi(z - ei + ej) + phi(z - ei - ej)) / (4 * h * h)
        expected = hess[rows, cols]
        assert np.abs(upper.ravel() - expected).max() <= 1e-5 * max(1.0, np.abs(expected).max())


@pytest.mark.parametrize("hessian", ["midpoint", "exact", "gauss_newton"])
def test_evaluator_returns_each_hessians_dynamics_derivatives(hessian, easy, functions):
    """What the solver evaluates for all stages at once, against the uncompiled stage functions
    called stage by stage: the RK4 step and its adjoint, the Newton system's Jacobian (transposed:
    RK4's, or close to it for the midpoint step) and the chosen curvature."""
    fns = functions["easy"]
    evaluator = _solver(easy, InteriorPointOptions(hessian=hessian), compiled=True).ev
    rng = np.random.default_rng(4)
    xs = easy.x0 + rng.normal(scale=0.2, size=(easy.N, 10))
    us, nu = rng.uniform(-20.0, 20.0, (easy.N, 4)), rng.normal(size=(easy.N, 10))
    x_next, jac_t, adjoint, curvature = evaluator.dynamics(xs, us, nu, hessian)
    rk4s_next, rk4s_jac_t, rk4s_adjoint, rk4s_curvature = evaluator.dynamics(xs, us, nu, hessian, rk4_jacobian=True)
    for a, b in ((x_next, rk4s_next), (adjoint, rk4s_adjoint), (curvature, rk4s_curvature)):
        np.testing.assert_array_equal(a, b)  # only the Jacobian changes
    rows, cols = upper_triangle(14)
    for k in (0, 17, easy.N - 1):
        ref_next, ref_jac = (np.asarray(out) for out in fns.step_jac(xs[k], us[k]))
        np.testing.assert_allclose(x_next[k], ref_next.ravel(), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(adjoint[k], ref_jac.T @ nu[k], rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(rk4s_jac_t[k], ref_jac.T, rtol=1e-10, atol=1e-10)
        if hessian == "midpoint":
            gap = np.abs(jac_t[k] - ref_jac.T).max()
            assert 0.0 < gap < 1e-3 * np.abs(ref_jac).max()
        else:
            np.testing.assert_allclose(jac_t[k], ref_jac.T, rtol=1e-10, atol=1e-10)
        rk4_curvature = np.asarray(fns.step_hess(xs[k], us[k], nu[k])).ravel()
        if hessian == "gauss_newton":
            assert np.all(curvature[k] == 0.0)
        elif hessian == "exact":
            np.testing.assert_allclose(curvature[k], rk4_curvature, rtol=1e-10, atol=1e-10)
        else:  # the midpoint step's: close to RK4's (O(dt^3)), not equal
            gap = np.abs(curvature[k] - rk4_curvature).max()
            assert 0.0 < gap <= 1e-2 * np.abs(rk4_curvature).max()
    assert len(rows) == curvature.shape[1] == len(cols)


def test_the_end_game_takes_rk4s_jacobian(easy, monkeypatch):
    """With the midpoint Hessian, the Newton system takes the midpoint step's Jacobian (the adjoint
    correction non-zero) until the barrier weight is at its final value, and RK4's from then on
    (the correction zero to rounding): the exact Newton method's end game."""
    solver = _solver(easy, InteriorPointOptions(), compiled=True)
    linearise, calls = solver.linearise, []

    def recording(p, rk4_jacobian=False):
        lin = linearise(p, rk4_jacobian)
        calls.append((rk4_jacobian, np.abs(lin["correction"]).max(), np.abs(lin["adjoint"]).max()))
        return lin

    monkeypatch.setattr(solver, "linearise", recording)
    solution = solve_interior_point(easy)
    assert solution.converged and len(calls) == solution.iterations + 1
    flags = [flag for flag, _, _ in calls]
    assert flags.index(True) > 0 and all(flags[flags.index(True):])  # from some iteration on, to the end
    for flag, correction, adjoint in calls[1:]:  # (the first iterate has no multipliers yet)
        assert correction < 1e-12 * adjoint if flag else correction > 1e-9 * adjoint  # measured 1e-16; 5e-8 to 5e-7


def test_a_crawl_at_one_barrier_weight_switches_to_the_exact_curvature(boxed, ip, monkeypatch):
    """After ``exact_after`` iterations at one barrier weight the run goes on with RK4's curvature and
    Jacobian to its end (the derivatives of ``hessian="exact"``: RK4's Hessian, no adjoint correction),
    and reaches the same optimum; by default (100) this drop never switches."""
    assert ip["boxed"].stats["exact_iterations"] == 0
    options = InteriorPointOptions(exact_after=2)
    solver = _solver(boxed, options, compiled=True)
    regularised_step, steps = solver.regularised_step, []

    def recording(p, lin, mu, system):
        exact_curvature = solver.ev.step_hess(p.xs[:-1], p.us, p.nu_dyn)[0]
        steps.append((mu, solver.hessian, np.abs(lin["dyn_curvature"] - exact_curvature).max(),
                      np.abs(lin["correction"]).max(), np.abs(lin["adjoint"]).max()))
        return regularised_step(p, lin, mu, system)

    monkeypatch.setattr(solver, "regularised_step", recording)
    solution = solve_interior_point(boxed, options)
    assert solution.converged and solution.stats["restarts"] == 0
    assert solution.stats["midpoint_line_search_failures"] == 0  # one step an iteration
    weights, hessians = [w for w, *_ in steps], [h for _, h, *_ in steps]
    first = hessians.index("exact")
    # the switch follows the first two iterations at one barrier weight, and holds to the end
    pairs = [k for k in range(1, len(steps)) if weights[k] == weights[k - 1]]
    assert first == pairs[0] + 1 and set(hessians[first:]) == {"exact"}
    assert solution.stats["exact_iterations"] == len(steps) - first
    for _, hessian, curvature_gap, correction, adjoint in steps[1:]:  # (the first iterate has no multipliers)
        if hessian == "exact":
            assert curvature_gap == 0.0 and correction < 1e-12 * adjoint
        else:
            assert curvature_gap > 0.0
    assert solution.cost == pytest.approx(ip["boxed"].cost, rel=1e-7)
    # the cached solver starts its next run with the options' curvature again
    assert _solver(boxed, InteriorPointOptions(), compiled=True).hessian == "midpoint"


def test_a_failed_line_search_of_the_midpoint_step_retries_with_rk4s_jacobian(easy, monkeypatch):
    """Where no trial of the midpoint Jacobian's step is acceptable, the iteration is taken again
    with RK4's Jacobian, and so are all later ones, before any feasibility step."""
    solver = _solver(easy, InteriorPointOptions(), compiled=True)
    line_search, seen = solver.line_search, []

    def failing_once(p, lin, *args):
        seen.append(lin["rk4_jacobian"])
        return None if len(seen) == 3 else line_search(p, lin, *args)

    monkeypatch.setattr(solver, "line_search", failing_once)
    solution = solve_interior_point(easy)
    assert solution.converged and solution.stats["midpoint_line_search_failures"] == 1
    assert seen[:3] == [False, False, False] and len(seen) > 3 and all(seen[3:])
    assert solution.stats["feasibility_steps"] == 0


@pytest.mark.parametrize("failure", ["line_search", "regularised_step"])
def test_a_run_that_finds_no_step_starts_again_at_a_larger_barrier_weight(easy, monkeypatch, failure):
    """Where no step is found (no acceptable trial, with either Jacobian, and no feasibility step;
    or no definite regularisation), the iteration restarts from the current point at
    ``restart_mu``, centred, and converges to the optimum; with ``restarts=0`` it reports the
    failure. A warm start (barrier weight ``mu_warm``, one stage) from the cold optimum."""
    reference = solve_interior_point(easy)
    guess, options = (reference.xs, reference.us), InteriorPointOptions()
    solver = _solver(easy, options, compiled=True)
    original, restart, calls, weights = getattr(solver, failure), solver.restart, [], []

    def failing(*args):
        calls.append(1)
        failing_calls = (2, 3) if failure == "line_search" else (2,)  # 3: the line search's retry with RK4's
        return None if len(calls) in failing_calls else original(*args)

    monkeypatch.setattr(solver, failure, failing)
    monkeypatch.setattr(solver, "feasibility_step", lambda *args: None)
    monkeypatch.setattr(solver, "restart", lambda *args: weights.append(restart(*args)) or weights[-1])
    solution = solve_interior_point(easy, guess=guess)
    assert solution.converged and solution.stats["restarts"] == len(weights) == 1, solution.status
    assert weights == [options.restart_mu]  # from mu_warm, 1e-5, or below
    assert solution.cost == pytest.approx(reference.cost, rel=1e-8)
    calls.clear()
    stopped = solve_interior_point(easy, InteriorPointOptions(restarts=0), guess=guess)
    expected = "line_search_failed" if failure == "line_search" else "regularisation_limit"
    assert not stopped.converged and stopped.status == expected and stopped.stats["restarts"] == 0


def _point_at(solver, solution) -> _Point:
    """An iterate at a solution: its states, torques and multipliers, slacks at the bounds' values
    (at least mu / lam, the solution's complementarity)."""
    nu, lam_u, lam_q = solution.duals
    _, c_u, c_q = solver.constraints(solution.xs, solution.us)
    mu = solution.stats["mu"]
    return _Point(xs=solution.xs.copy(), us=solution.us.copy(), s_u=np.maximum(c_u, mu / lam_u),
                  s_q=np.maximum(c_q, mu / lam_q), lam_u=lam_u.copy(), lam_q=lam_q.copy(), nu_dyn=nu.copy())


def test_the_adjoint_correction_makes_rk4s_optimum_the_fixed_point(easy):
    """From the exact Newton method's optimum (RK4's Jacobian and curvature) with its multipliers,
    one Newton step with the midpoint step's Jacobian stays there: the correction
    (dF/dz - dF_mid/dz)' nu makes it so. Without it the step moves away. Measured: 8e-10 rad and
    6e-9 N m with the correction, 5e-3 and 3e-2 without."""
    exact = solve_interior_point(easy, InteriorPointOptions(hessian="exact"))
    assert exact.converged
    solver = _solver(easy, InteriorPointOptions(), compiled=True)
    p = _point_at(solver, exact)
    lin = solver.linearise(p)
    mu = exact.stats["mu"]
    assert solver.stationarity(p, lin) < 1e-9  # RK4's stationarity, at RK4's optimum
    assert np.abs(lin["correction"]).max() > 1e-7  # the two Jacobians differ
    moves = []
    for terms in (lin, {**lin, "correction": np.zeros_like(lin["correction"])}):
        step = solver.newton_step(p, terms, mu, 0.0, solver.condense(p, terms, mu, solver.margin_curvature(p, terms)))
        assert step is not None
        moves.append(max(np.abs(step["dxs"]).max(), np.abs(step["dus"]).max()))
    assert moves[0] < 1e-7 < 1e-3 < moves[1]


def test_margin_curvature_weighs_each_margins_hessian_where_it_was_evaluated(boots, ip, functions):
    """At the nodes near contact the curvature is -lam' d2h, from Hessians evaluated at the
    nodes' joints, or, for nodes moved less than curvature_reuse since, at the joints where they
    were evaluated (the uncompiled weighted Hessian as reference); zero elsewhere."""
    fns = functions["boots"]
    solver = _solver(boots, InteriorPointOptions(), compiled=True)
    solver.reset_caches()
    p = _point_at(solver, ip["boots"])
    nu_ = boots.nu

    def near_nodes(point, lin):
        margins = np.minimum(lin["c_q"][:, 2 * nu_:], point.s_q[:, 2 * nu_:])
        return np.flatnonzero(margins.min(axis=1) < solver.options.curvature_distance)

    def expected(joints, lam):
        upper = np.asarray(fns.collision_hess(joints, -lam)).ravel()
        rows, cols = upper_triangle(nu_)
        block = np.zeros((nu_, nu_))
        block[rows, cols] = block[cols, rows] = upper
        return block

    lin = solver.linearise(p)
    near = near_nodes(p, lin)
    assert 4 <= len(near) < boots.N
    curvature = solver.margin_curvature(p, lin)
    for k in range(boots.N):
        reference = expected(p.xs[k + 1, JOINT_ANGLES], p.lam_q[k, 2 * nu_:]) if k in near else 0.0
        np.testing.assert_allclose(curvature[k], reference, rtol=1e-9, atol=1e-12)
    # Move half of the near nodes by 5 mrad (kept) and the other half by 20 mrad (evaluated
    # again), and change every multiplier: the kept Hessians are weighed by the new multipliers.
    evaluated = solver.counts["margin_hessians"]
    moved = dataclasses.replace(p, xs=p.xs.copy(), lam_q=1.5 * p.lam_q)
    little, far = near[::2], near[1::2]
    moved.xs[little + 1, JOINT_ANGLES] += 0.005
    moved.xs[far + 1, JOINT_ANGLES] += 0.02
    lin = solver.linearise(moved)
    now_near = near_nodes(moved, lin)
    curvature = solver.margin_curvature(moved, lin)
    for k in np.intersect1d(now_near, near):
        where = p if k in little else moved
        np.testing.assert_allclose(curvature[k], expected(where.xs[k + 1, JOINT_ANGLES], moved.lam_q[k, 2 * nu_:]),
                                   rtol=1e-9, atol=1e-12)
    assert solver.counts["margin_hessians"] - evaluated == len(np.setdiff1d(now_near, np.intersect1d(now_near, little)))


def test_margins_curvature_reuse_reaches_the_same_optimum_with_fewer_evaluations(boots, ip):
    """Each margin's Hessian is kept while its node moves less than ``curvature_reuse``: the
    gradients stay exact, so the optimum is the same as with every Hessian evaluated afresh
    (``curvature_reuse=0``), with fewer evaluations; the kept ones do not leak into the next solve."""
    fresh = solve_interior_point(boots, InteriorPointOptions(curvature_reuse=0.0))
    reused = ip["boots"]  # the default, 0.01 rad
    assert fresh.converged and reused.converged
    assert reused.cost == pytest.approx(fresh.cost, rel=1e-9)
    np.testing.assert_allclose(reused.xs, fresh.xs, atol=1e-6)
    # Measured: 34 evaluations afresh against 11 kept up to 0.01 rad, the same 18 iterations.
    assert 0 < reused.stats["margin_hessians"] < 0.5 * fresh.stats["margin_hessians"]
    # A warm solve does not depend on what the solver (shared by problems of one structure) solved
    # before: after a drop 0.002 rad away, whose Hessians would be kept if they leaked, and after
    # one 0.5 rad away, the same iterates bit for bit.
    guess = (reused.xs, reused.us)
    warm = []
    for shift in (0.002, 0.5):
        solve_interior_point(boots.with_initial_state(boots.x0 + shift * np.eye(10)[0]))
        warm.append(solve_interior_point(boots, guess=guess, duals=reused.duals))
    assert warm[0].iterations == warm[1].iterations > 0
    assert warm[0].stats["margin_hessians"] > 0
    np.testing.assert_array_equal(warm[0].xs, warm[1].xs)


def test_inertia_correction_follows_ipopts_rule(easy, monkeypatch):
    """The sequence of delta trials, with a stub sweep that is definite from a threshold on:
    zero first, then 1e-4 cost_scale growing by 100; after a regularised iteration delta_last / 3
    first (never zero), growing by 8; None and delta = 0 when no trial is definite."""
    solver = _solver(easy, InteriorPointOptions(), compiled=True)
    scale = solver.options.cost_scale
    trials, threshold = [], [1e-3 * scale]

    def sweep(p, lin, mu, delta, curvature):
        trials.append(delta)
        return {"delta": delta} if delta >= threshold[0] else None

    monkeypatch.setattr(solver, "newton_step", sweep)
    solver.delta = solver.delta_last = 0.0

    def step() -> list[float]:
        trials.clear()
        solver.regularised_step(None, None, 1e-3, None)
        return list(trials)

    assert step() == pytest.approx([0.0, 1e-4 * scale, 1e-2 * scale])
    assert solver.delta == solver.delta_last == pytest.approx(1e-2 * scale)
    assert step() == pytest.approx([1e-2 * scale / 3])
    assert step() == pytest.approx([1e-2 * scale / 9])
    assert step() == pytest.approx([1e-2 * scale / 27, 8e-2 * scale / 27])  # below the threshold: x8
    threshold[0] = 0.0  # definite from now on: delta keeps shrinking, zero is not tried
    assert step()[0] == pytest.approx(8e-2 * scale / 81)
    solver.delta = 0.0  # an unregularised iteration: zero first again
    assert step() == [0.0]
    threshold[0] = np.inf
    solver.delta = 0.0
    assert solver.regularised_step(None, None, 1e-3, None) is None
    assert solver.delta == 0.0


def test_filter_acceptance_is_only_lost_as_the_infeasibility_grows():
    """The line search skips the margins of trials that fail without them (they only add to
    theta): that needs a filter verdict monotone in theta_t, and ``acceptable`` free of effects."""
    rng = np.random.default_rng(5)
    filter_ = _Filter()
    filter_.bounds(1.0)
    filter_.entries = [(0.5, -1.0), (0.1, 0.5), (0.02, 2.0)]
    for _ in range(20000):
        theta, phi = 10.0 ** rng.uniform(-6, 1), rng.uniform(-2, 3)
        theta_t, phi_t = 10.0 ** rng.uniform(-7, 5), rng.uniform(-2, 3)
        alpha, slope = 10.0 ** rng.uniform(-6, 0), rng.normal() * 10.0 ** rng.uniform(-4, 2)
        grown = theta_t * (1.0 + 10.0 ** rng.uniform(-8, 2))
        if not filter_.acceptable(theta, phi, theta_t, phi_t, alpha, slope):
            assert not filter_.acceptable(theta, phi, grown, phi_t, alpha, slope)
    assert filter_.entries == [(0.5, -1.0), (0.1, 0.5), (0.02, 2.0)]


# --- 4. warm starts ------------------------------------------------------------------------------

def test_warm_start_from_a_neighbouring_drop_in_the_box(boxed, ip):
    neighbour = solve_interior_point(boxed.with_initial_pitch(np.deg2rad(85.0)))
    cold = ip["boxed"]
    warm = solve_interior_point(boxed, guess=(neighbour.xs, neighbour.us))
    assert neighbour.converged and warm.converged
    np.testing.assert_array_equal(warm.xs[0], boxed.x0)  # the guess's first state is replaced
    assert warm.iterations < cold.iterations  # measured 14 against 17
    assert warm.cost == pytest.approx(cold.cost, rel=1e-7)  # measured rel 7.4e-9
    # With the neighbour's multipliers too.
    with_duals = solve_interior_point(boxed, guess=(neighbour.xs, neighbour.us), duals=neighbour.duals)
    assert with_duals.converged and with_duals.iterations < warm.iterations  # measured 11 against 14
    assert with_duals.cost == pytest.approx(cold.cost, rel=1e-7)


def test_a_warm_starts_multipliers_start_at_least_at_the_dual_floor(boxed, ip):
    solution = ip["boxed"]
    options = InteriorPointOptions(max_iter=0)
    mu = options.mu_warm
    start, *_ = _solver(boxed, options, compiled=True).run(solution.xs.copy(), solution.us.copy(), mu,
                                                            solution.duals)
    for given, lam, slack in ((solution.duals[1], start.lam_u, start.s_u), (solution.duals[2], start.lam_q, start.s_q)):
        floor = options.dual_floor * mu / slack
        lifted = given < floor
        assert np.all(lam >= floor * (1 - 1e-12))
        np.testing.assert_array_equal(lam[~lifted], given[~lifted])  # the others as given
        # the optimum's multipliers of bounds away from contact are about its last barrier
        # weight (tol / 10) over their slacks: far below the floor
        assert np.count_nonzero(lifted) > 0.5 * lifted.size


def test_warm_start_from_a_neighbouring_drop_on_the_constraint(boots, ip):
    # Pitch +3 deg. (From +5 deg, the warm start reaches another local optimum, cost 89.383
    # against 96.470, which Ipopt also reaches from that guess: a property of the problem.)
    x0 = boots.x0.copy()
    x0[PITCH] = np.deg2rad(3.0)
    neighbour = solve_interior_point(boots.with_initial_state(x0))
    rest = solve_interior_point(boots, InteriorPointOptions(start="rest"))
    cold = ip["boots"]
    warm = solve_interior_point(boots, guess=(neighbour.xs, neighbour.us))
    assert neighbour.converged and warm.converged and rest.converged
    assert warm.iterations < rest.iterations < cold.iterations  # measured 7, 11, 22 (13 + 9)
    assert warm.cost == pytest.approx(cold.cost, rel=5e-9)  # measured rel 4.7e-10
    assert warm.min_link_distance >= CLEARANCE - 1e-5
    assert "start" not in warm.stats  # a guess skips the collision-free start
    assert warm.stats["repaired_nodes"] == 0  # a neighbour's optimum has no node in deep collision


# --- 5. screening far margins out ----------------------------------------------------------------

@pytest.fixture(scope="module")
def every_margin(boots):
    """The boots problem solved with every margin evaluated at every iterate."""
    return solve_interior_point(boots, InteriorPointOptions(screen_distance=None))


def test_the_screen_evaluates_a_margin_again_where_its_bound_may_fail():
    """A screened margin is evaluated where ``h_j(q_ref) - L_j' |q - q_ref|`` may be below half the
    screen distance, and reported for admission where it is then below the distance."""
    lipschitz = np.array([[0.5, 0.25], [0.0, 0.4]])  # margin 1 does not depend on joint 0
    screen = _Screen(3, 2, lipschitz)
    far = np.array([[True, True], [True, False], [False, False]])
    screen.screen_out(far, np.zeros((3, 2)), np.array([[0.1, 0.2], [0.06, 0.0], [0.0, 0.0]]))
    np.testing.assert_array_equal(screen.working, ~far)
    q = np.array([[0.1, 0.0], [0.0, 0.0], [5.0, 5.0]])
    # (0, 0): 0.1 - 0.5 * 0.1 = 0.05 >= 0.025; (0, 1): 0.2 (joint 0 does not move it); (1, 0): 0.06
    np.testing.assert_array_equal(screen.to_evaluate(q, 0.05), ~far)
    q[0] = [0.1, 0.11]  # (0, 0): 0.1 - 0.05 - 0.0275 < 0.025; (0, 1): 0.2 - 0.044 still above
    q[1] = [0.0, 0.15]  # (1, 0): 0.06 - 0.0375 < 0.025
    expected = [[True, False], [True, True], [True, True]]
    np.testing.assert_array_equal(screen.to_evaluate(q, 0.05), expected)
    np.testing.assert_array_equal(screen.to_evaluate(q, None), np.ones((3, 2), dtype=bool))
    joining = screen.record(np.array(expected), q, np.array([[0.07, np.nan], [0.04, 0.0], [0.0, 0.0]]), 0.05)
    np.testing.assert_array_equal(joining, [[False, False], [True, False], [False, False]])  # (0, 0) stays out
    np.testing.assert_array_equal(screen.q_ref[:2, 0], q[:2])  # their new references
    np.testing.assert_array_equal(screen.q_ref[0, 1], [0.0, 0.0])  # not evaluated: the old one
    np.testing.assert_array_equal(screen.to_evaluate(q, 0.05), ~far)  # both now referenced at q


def test_the_margins_lipschitz_bound_holds_between_random_configurations(boots, functions):
    """``|h_j(q) - h_j(q')| <= L_j' |q - q'|`` for 4000 pairs of configurations of the widened joint
    box, drawn independently of the 2048 that set L (measured: at most 0.66 of the bound); L is
    zero where a margin does not depend on a joint."""
    lim = boots.limits
    fns = functions["boots"]
    lipschitz = _margin_lipschitz(ocp_functions(boots), lim.joint_lower, lim.joint_upper)
    assert lipschitz.shape == (fns.nc, boots.nu)
    rng = np.random.default_rng(7)
    n = 4000
    q = lim.joint_lower - 0.5 + (lim.joint_upper - lim.joint_lower + 1.0) * rng.random((n, boots.nu))
    moved = q + rng.uniform(-0.3, 0.3, q.shape)
    margins = fns.collision.map(n)
    change = np.abs(np.asarray(margins(q.T)) - np.asarray(margins(moved.T))).T  # (n, nc)
    bound = np.abs(q - moved) @ lipschitz.T
    assert np.all(change <= bound)
    trunk_front = fns.collision_pairs.index(("trunk", "front_knee"))
    np.testing.assert_array_equal(lipschitz[trunk_front, 2:], 0.0)  # the hind joints do not move it


def test_a_margin_found_to_join_still_joins_when_its_jacobian_is_asked_at_the_same_point(boots):
    """A screened margin evaluated at a trial (values only) and found below the screen distance
    joins at the next iterate; evaluating the margins again there for their Jacobians must keep
    it joining (its bound, now from that point, would skip it) and give its Jacobian."""
    solver = _solver(boots, InteriorPointOptions(), compiled=True)
    solver.reset_caches()
    d = solver.options.screen_distance
    q = np.repeat(boots.x0[None, 2:6], boots.N, axis=0)  # the joint angles
    values = solver.evaluated_margins(q, False)["values"]
    near = (values >= d / 2) & (values < d)  # measured: one pair at every node, 97 mm
    assert near.any()
    solver.screen.screen_out(near, q + 0.1, np.zeros_like(values))  # references that bound nothing at q
    solver.margin_cache = None
    found = solver.evaluated_margins(q, False)["joining"]
    np.testing.assert_array_equal(found, near)
    again = solver.evaluated_margins(q, True)
    np.testing.assert_array_equal(again["joining"], near)
    assert np.all(np.abs(again["jac_t"]).sum(axis=1)[near] > 0)


def test_screened_margins_reach_the_optimum_of_every_margin(boots, ip, every_margin):
    """Margins farther than ``screen_distance`` from contact leave the iteration and join it again as
    they approach (screened from the start of the constrained stage, mu = 1e-3, to make it so): the
    optimum is the one with every margin, with fewer evaluations."""
    screened = solve_interior_point(boots, InteriorPointOptions(screen_distance=0.03, screen_mu=1e-3))
    assert every_margin.converged and screened.converged and ip["boots"].converged
    assert screened.stats["admitted_margins"] > 0  # margins came within 3 cm during the iteration
    assert screened.stats["screen_failures"] == 0
    # Measured: 922 and 3120 (the default, 10 cm once mu <= 1e-4) against 4320 margin evaluations.
    assert screened.stats["margin_evaluations"] < 0.6 * every_margin.stats["margin_evaluations"]
    for solution in (screened, ip["boots"]):  # measured: rel 2e-10, 2e-8 rad
        assert solution.cost == pytest.approx(every_margin.cost, rel=1e-8)
        np.testing.assert_allclose(solution.xs[:, ANGLES], every_margin.xs[:, ANGLES], atol=2e-6)
    # The returned multipliers are those of every margin, positive: a warm start takes them.
    assert np.all(screened.duals[2] > 0)
    warm = solve_interior_point(boots, guess=(screened.xs, screened.us), duals=screened.duals)
    assert warm.converged and warm.cost == pytest.approx(every_margin.cost, rel=1e-8)


def test_a_screened_margin_that_its_bound_missed_is_caught_before_convergence(boots, functions, monkeypatch):
    """With a bound that never asks for an evaluation (L = 0), the margins that approach contact stay
    screened and pass through it; the check of every margin before convergence finds them, and the
    iteration goes on with every margin to a feasible KKT point. (Measured: the local optimum of
    cost 89.383 that a warm start from +5 deg also reaches, against 96.470 from the default start.)"""
    solver = _solver(boots, InteriorPointOptions(), compiled=True)
    monkeypatch.setattr(solver.screen, "lipschitz", np.zeros_like(solver.screen.lipschitz))
    solution = solve_interior_point(boots, InteriorPointOptions(screen_distance=0.03, screen_mu=1e-3))
    assert solution.stats["screen_failures"] == 1
    assert solution.converged and solution.stats["complementarity"] <= TOL
    assert _margins(functions["boots"], solution.xs).min() >= -1e-8
    assert solution.min_link_distance >= CLEARANCE - 1e-5


# --- 6. honest non-convergence -------------------------------------------------------------------

def test_max_iter_is_reported_honestly(boxed, boots):
    short = solve_interior_point(boxed, InteriorPointOptions(max_iter=2))
    assert not short.converged and short.status == "max_iter" and short.iterations == 2
    stats = short.stats
    assert max(stats["stationarity"], stats["primal"], stats["complementarity"]) > TOL  # measured 5.7e-2
    json.dumps(stats)

    # With the collision-free start, both solves stop: their iterations add up.
    short = solve_interior_point(boots, InteriorPointOptions(max_iter=2))
    assert not short.converged and short.status == "max_iter"
    assert short.stats["start"]["status"] == "max_iter" and short.iterations == 4


# --- 7. input checks ---------------------------------------------------------------------------

def test_bad_duals_are_refused(easy, ip):
    duals = ip["easy"].duals
    assert [d.shape for d in duals] == [(50, 10), (50, 8), (50, 8)]  # no margins in the box
    with pytest.raises(SolverError, match=r"duals must be 3 arrays, gaps \(50, 10\), .* got 2 arrays"):
        solve_interior_point(easy, guess=(ip["easy"].xs, ip["easy"].us), duals=duals[:2])
    with pytest.raises(SolverError, match=r"\(state bounds and margins\) must have shape \(50, 8\), got \(50, 14\)"):
        solve_interior_point(easy, duals=(duals[0], duals[1], np.ones((50, 14))))
    with pytest.raises(SolverError, match=r"duals\[1\] \(torque bounds\) must be positive"):
        solve_interior_point(easy, duals=(duals[0], -duals[1], duals[2]))
    with pytest.raises(SolverError, match=r"duals\[2\] \(state bounds and margins\) must be positive"):
        solve_interior_point(easy, duals=(duals[0], duals[1], 0 * duals[2]))
    with pytest.raises(SolverError, match=r"duals\[0\] \(gaps\) must be finite"):
        solve_interior_point(easy, duals=(np.full((50, 10), np.nan), duals[1], duals[2]))


@pytest.mark.parametrize(("options", "message"), [
    ({"hessian": "bogus"}, "unknown hessian 'bogus'"),
    ({"curvature_distance": -1.0}, "curvature_distance must be a finite number >= 0"),
    ({"curvature_distance": "0.01"}, "curvature_distance must be a finite number >= 0"),
    ({"curvature_reuse": float("nan")}, "curvature_reuse must be a finite number >= 0"),
    ({"curvature_reuse": float("inf")}, "curvature_reuse must be a finite number >= 0"),
    ({"start": "x"}, "unknown start 'x'"),
    ({"mu_factor": 1.5}, r"mu_factor must be in \(0, 1\)"),
    ({"mu_factor": 0.0}, "mu_factor must be a positive finite number"),
    ({"mu_superlinear": 1.0}, "mu_superlinear > 1"),
    ({"mu_superlinear": float("inf")}, "mu_superlinear must be a positive finite number"),
    ({"tol": 0.0}, r"tol must be a number in \(0, 0.01\]"),
    ({"tol": float("nan")}, r"tol must be a number in \(0, 0.01\]"),
    ({"tol": True}, r"tol must be a number in \(0, 0.01\]"),
    ({"mu_init": -1.0}, "mu_init must be a positive finite number"),
    ({"mu_warm": float("nan")}, "mu_warm must be a positive finite number"),
    ({"mu_box_start": float("inf")}, "mu_box_start must be a positive finite number"),
    ({"box_start_tol": 0.0}, r"box_start_tol must be a number in \(0, 0.01\]"),
    ({"screen_mu": float("nan")}, "screen_mu must be a positive finite number"),
    ({"bound_push": 0.0}, "bound_push must be a positive finite number"),
    ({"screen_distance": 0.0}, "screen_distance must be a positive finite number"),
    ({"screen_distance": float("inf")}, "screen_distance must be a positive finite number"),
    ({"dual_floor": -0.1}, "dual_floor must be a finite number >= 0"),
    ({"dual_floor": float("inf")}, "dual_floor must be a finite number >= 0"),
    ({"verbose": "no"}, "verbose must be True or False"),
    ({"repair_depth": True}, "repair_depth must be >= 0"),
    ({"repair_depth": float("inf")}, "repair_depth must be >= 0"),
    ({"repair_depth": "0.02"}, "repair_depth must be >= 0"),
    ({"max_iter": -1}, "max_iter must be an integer >= 0"),
    ({"max_iter": float("nan")}, "max_iter must be an integer >= 0"),
    ({"threads": 0}, "threads must be an integer from 1 to 256"),
    ({"restarts": -1}, "restarts must be an integer >= 0"),
    ({"restart_mu": 0.0}, "restart_mu must be a positive finite number"),
    ({"exact_after": 0}, "exact_after must be an integer >= 1"),
    ({"exact_after": 2.5}, "exact_after must be an integer >= 1"),
])
def test_bad_options_are_refused(options, message):
    with pytest.raises(SolverError, match=message):
        InteriorPointOptions(**options)


def test_the_box_stage_stops_at_its_own_tolerance(planar_model):
    """The cold start's first stage (the collision-free box) stops at ``box_start_tol``; the
    constrained solve still converges to ``tol``, at the same optimum on this short drop."""
    problem = Problem(model=planar_model, horizon=0.06).with_initial_pitch(0.8)
    loose = solve_interior_point(problem, InteriorPointOptions(box_start_tol=1e-2))
    tight = solve_interior_point(problem, InteriorPointOptions(box_start_tol=1e-8))
    assert loose.converged and tight.converged
    assert loose.stats["start"]["iterations"] < tight.stats["start"]["iterations"]
    assert loose.cost == pytest.approx(tight.cost, rel=1e-7)


def test_colliding_initial_state_is_refused(planar_model):
    x0 = standing_state()
    x0[2:6] = (0.78, -1.58, -1.0, -0.3)  # front thigh through the hind shank
    with pytest.raises(SolverError, match="initial joint angles violate the self-collision"):
        solve_interior_point(Problem(model=planar_model, horizon=0.004, x0=x0))


# --- 8. the two cold starts ---------------------------------------------------------------------

def test_rest_and_collision_free_box_starts_both_converge(boots, ip):
    box = ip["boots"]
    rest = solve_interior_point(boots, InteriorPointOptions(start="rest"))
    assert box.converged and rest.converged, rest.status
    first = box.stats["start"]
    assert first["box"] == "collision_free" and first["status"] == "converged"
    assert box.iterations > first["iterations"] > 0  # measured 22 in all, 13 in the box
    assert "start" not in rest.stats
    # Here both reach the same optimum (measured rel 1.6e-8; not true of every problem).
    assert rest.cost == pytest.approx(box.cost, rel=2e-7)
    assert rest.min_link_distance >= CLEARANCE - 1e-5
    _assert_within_limits(rest)


# --- 9. command line -----------------------------------------------------------------------------

def test_cli_solves_with_ip(capsys):
    assert main(["--pitch", "30", "--solver", "ip", "--horizon", "0.05", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["converged"] is True and report["status"] == "converged" and report["solver"] == "ip"
    assert report["initial_pitch_deg"] == pytest.approx(30.0)
    assert report["final_pitch_deg"] < 30.0
    assert report["max_constraint_violation"] < 1e-6
    assert report["min_link_distance_m"] >= CLEARANCE - 1e-5  # mechanical box: the constraint is on


def test_cli_multistart_with_ip(capsys):
    """``--starts`` with the IP: the best of the default and the random starts, every start listed."""
    assert main(["--pitch", "30", "--solver", "ip", "--starts", "2", "--horizon", "0.05", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["converged"] is True and report["solver"] == "ip"
    assert report["min_link_distance_m"] >= CLEARANCE - 1e-5
    assert [run["start"] for run in report["starts"]] == ["default", "random 1", "random 2"]
    converged = [run for run in report["starts"] if run["converged"]]
    assert report["kept_start"] == min(converged, key=lambda run: run["cost"])["start"]
    assert report["cost"] == min(run["cost"] for run in converged)


def test_feasibility_step_rescues_a_failed_line_search(planar_model):
    """Full size (N = 500): the +90 deg drop warm-started from the 85 deg optimum as it is (not
    shifted, no multipliers). Without the feasibility step its line search failed after 7
    iterations (cost 1338.06, infeasible); with it, one such step and convergence to an
    optimum next to the cold start's (measured: 39 iterations, cost 1556.10 against 1555.72,
    relative 2.4e-4). With every
    node's margins evaluated: screening far nodes out takes another path, which needs no such step."""
    problem = Problem(model=planar_model).with_initial_pitch(np.deg2rad(90.0))
    neighbour = solve_interior_point(problem.with_initial_pitch(np.deg2rad(85.0)))
    warm = solve_interior_point(problem, InteriorPointOptions(screen_distance=None),
                                guess=(neighbour.xs, neighbour.us))
    assert neighbour.converged and warm.converged, warm.status
    assert warm.stats["feasibility_steps"] >= 1
    assert warm.cost == pytest.approx(solve_interior_point(problem).cost, rel=5e-4)
    assert warm.min_link_distance >= CLEARANCE - 1e-5
