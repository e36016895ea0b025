import dataclasses

import casadi as ca
import numpy as np
import pytest

from cheetah_ocp.exceptions import SolverError, SolverFailedError, TrajectoryFileError
from cheetah_ocp.problem import Limits, Problem, standing_state
from cheetah_ocp.shooting import ShootingNLP, ShootingOptions, shooting_nlp, solve_shooting
from cheetah_ocp.simulation import rollout
from cheetah_ocp.solvers import solve
from cheetah_ocp.trajectory import load_solution, save_solution


@pytest.fixture(scope="module")
def nlp(small_problem, small_functions):
    return ShootingNLP(small_problem, small_functions)


@pytest.fixture(scope="module")
def solution(small_problem):
    return solve_shooting(small_problem, compiled=False)


def _random_point(nlp, rng):
    xs = nlp.problem.x0 + 0.3 * rng.standard_normal((nlp.problem.N + 1, 10))
    us = 5.0 * rng.standard_normal((nlp.problem.N, 4))
    return nlp.pack(xs, us)


def test_given_derivatives_equal_casadi_automatic_ones(nlp):
    """The assembled Jacobian and Lagrangian Hessian match CasADi's AD of the whole NLP."""
    rng = np.random.default_rng(0)
    w, p = nlp.nlp["x"], nlp.nlp["p"]
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", nlp.nlp["g"].shape[0])
    lagrangian = lam_f * nlp.nlp["f"] + ca.dot(lam_g, nlp.nlp["g"])
    auto_jac = ca.Function("j", [w, p], [ca.jacobian(nlp.nlp["g"], w)])
    auto_hess = ca.Function("h", [w, p, lam_f, lam_g], [ca.triu(ca.hessian(lagrangian, w)[0])])
    auto_grad = ca.Function("g", [w, p], [ca.gradient(nlp.nlp["f"], w)])
    given = nlp._derivatives
    for _ in range(3):
        wv, pv = _random_point(nlp, rng), nlp.problem.x0
        lf, lg = rng.uniform(0.5, 2.0), rng.standard_normal(lam_g.shape[0])
        np.testing.assert_allclose(given["jac_g"](wv, pv)[1].full(), auto_jac(wv, pv).full(), atol=1e-10)
        np.testing.assert_allclose(given["hess_lag"](wv, pv, lf, lg).full(), auto_hess(wv, pv, lf, lg).full(),
                                   atol=1e-8, rtol=1e-8)
        np.testing.assert_allclose(given["grad_f"](wv, pv)[1].full(), auto_grad(wv, pv).full(), atol=1e-10)


def test_nlp_is_parametric_in_x0(nlp, small_problem):
    assert nlp.nlp["p"].shape == (10, 1)
    w = nlp.pack(np.tile(small_problem.x0, (small_problem.N + 1, 1)), np.zeros((small_problem.N, 4)))
    g = ca.Function("g", [nlp.nlp["x"], nlp.nlp["p"]], [nlp.nlp["g"]])
    initial = slice(10, 20)  # rows of x_0 - x0, after the first stage's gap
    assert np.abs(g(w, small_problem.x0).full()[initial]).max() == 0.0
    assert np.abs(g(w, np.zeros(10)).full()[initial]).max() > 0.1


def test_solution_is_optimal_and_physical(solution, small_problem):
    assert solution.converged and solution.status == "Solve_Succeeded"
    assert solution.max_constraint_violation < 1e-8
    assert solution.resimulation_gap_deg < 1e-6
    assert solution.angular_momentum_drift < 1e-8
    lim = small_problem.limits
    assert np.all(np.abs(solution.us) <= lim.torque + 1e-6)
    assert np.all(solution.xs[:, 2:6] >= lim.joint_lower - 1e-6)
    assert np.all(solution.xs[:, 2:6] <= lim.joint_upper + 1e-6)
    np.testing.assert_allclose(solution.xs[0], small_problem.x0, atol=1e-10)
    # The legs counter-rotate the trunk: pitch decreases from 30 deg toward 0.
    assert solution.final_pitch < small_problem.x0[0]


def test_optimum_is_a_local_minimum(nlp, solution, small_problem, small_functions):
    """Feasible perturbations of the torques (re-rolled through the dynamics) cost more."""
    rng = np.random.default_rng(1)
    cost = ca.Function("J", [nlp.nlp["x"]], [nlp.nlp["f"]])
    base = float(cost(nlp.pack(solution.xs, solution.us)))
    assert base == pytest.approx(solution.cost, rel=1e-9)
    lim = small_problem.limits
    for _ in range(5):
        us = np.clip(solution.us + 0.05 * rng.standard_normal(solution.us.shape), -lim.torque, lim.torque)
        xs = [small_problem.x0]
        for u in us:
            xs.append(np.asarray(small_functions.step(xs[-1], u)).ravel())
        xs = np.array(xs)
        if np.all((xs[:, 2:6] >= lim.joint_lower) & (xs[:, 2:6] <= lim.joint_upper)):
            assert float(cost(nlp.pack(xs, us))) > base


def test_warm_start_converges_quickly(small_problem, solution):
    nearby = small_problem.with_initial_pitch(small_problem.x0[0] + np.deg2rad(2.0))
    warm = solve_shooting(nearby, guess=(solution.xs, solution.us), duals=solution.duals, compiled=False)
    cold = solve_shooting(nearby, compiled=False)
    assert warm.converged and cold.converged
    assert warm.iterations < cold.iterations
    assert warm.cost == pytest.approx(cold.cost, rel=1e-6)
    assert warm.stats["backend_options"]["warm_start_init_point"] == "yes"  # recorded, as Ipopt was given
    assert cold.stats["backend_options"] == {}


def test_fatrop_agrees_with_ipopt(small_problem):
    """On the collision-free box, without the self-collision constraint (with it:
    ``test_collision_constraints.py::test_fatrop_agrees_with_ipopt_on_the_constraint``)."""
    boxed = dataclasses.replace(small_problem, limits=Limits.for_model(small_problem.model, "collision_free"))
    ipopt = solve_shooting(boxed, compiled=False)
    fatrop = solve_shooting(boxed, ShootingOptions(backend="fatrop"), compiled=False)
    assert ipopt.converged and fatrop.converged, fatrop.status
    assert fatrop.status == "Success (return flag 0)"
    assert fatrop.cost == pytest.approx(ipopt.cost, rel=1e-5)
    np.testing.assert_allclose(fatrop.us, ipopt.us, atol=1e-3)
    # FATROP names no status: its flag 1 is MaxIterExceeded, after max_iter + 1 iterations (its own count)
    capped = solve_shooting(boxed, ShootingOptions(backend="fatrop", max_iter=2), compiled=False)
    assert not capped.converged and capped.status == "MaxIterExceeded (return flag 1)" and capped.iterations == 3


def test_not_converged_is_reported(small_problem, tmp_path):
    short = solve_shooting(small_problem, ShootingOptions(max_iter=2), compiled=False)
    assert not short.converged
    assert short.status == "Maximum_Iterations_Exceeded"
    path = save_solution(short, tmp_path / "short.npz")
    assert not load_solution(path).converged


def test_bad_warm_start_and_backend(small_problem):
    with pytest.raises(SolverError, match=r"duals\[0\] \(lam_g\) must have shape \(656,\), got \(3,\)"):
        solve_shooting(small_problem, duals=(np.zeros(3), np.zeros(3)), compiled=False)
    with pytest.raises(SolverError, match="unknown backend 'snopt'"):
        ShootingOptions(backend="snopt")
    with pytest.raises(SolverError, match=r"duals\[0\] \(lam_g\) must be finite"):
        solve_shooting(small_problem, duals=(np.full(656, np.nan), np.zeros(570)), compiled=False)
    with pytest.raises(SolverError, match="fatrop takes no multipliers"):
        solve_shooting(small_problem, ShootingOptions(backend="fatrop"), duals=(np.zeros(656), np.zeros(570)),
                       compiled=False)


@pytest.mark.parametrize(("options", "message"), [
    ({"start": "bogus"}, "unknown start 'bogus'"),
    ({"tol": float("nan")}, r"tol must be a number in \(0, 0.01\]"),
    ({"max_iter": -5}, "max_iter must be an integer from 0 to 2147483647"),
    ({"max_iter": 2**32}, "max_iter must be an integer from 0 to 2147483647"),
    ({"threads": 0}, "threads must be an integer from 1 to 256"),
    ({"extra": ["tol"]}, "extra must be a dict"),
    ({"extra": {"tol": 1e-4}}, r"extra\['tol'\]: set tol by its own field"),
    ({"extra": {"max_iter": 2**40}}, r"extra\['max_iter'\]: set max_iter by its own field"),
    ({"extra": {"mu_init": [1e-3]}}, "extra must map option names to strings or numbers"),
    ({"verbose": 1}, "verbose must be True or False"),
])
def test_bad_options_are_refused(options, message):
    with pytest.raises(SolverError, match=message):
        ShootingOptions(**options)


def test_bad_initial_states_are_refused(small_problem):
    nlp = shooting_nlp(small_problem, compiled=False)
    guess = small_problem.cold_start_guess()
    for x0 in (np.zeros(9), np.full(10, np.nan), np.zeros((10, 2))):
        with pytest.raises(SolverError, match="x0 must be 10 finite numbers"):
            nlp.solve(x0, guess=guess)


def test_options_of_no_solver_are_refused(small_problem):
    with pytest.raises(SolverError, match="options must be ShootingOptions, InteriorPointOptions or DDPOptions"):
        solve(small_problem, {"backend": "ipopt"})


def test_an_acceptable_level_is_not_convergence(small_problem):
    """Ipopt stopping at its looser acceptable tolerances (CasADi calls it a success) is not converged."""
    loose = {"acceptable_iter": 1, "acceptable_tol": 1e6, "acceptable_constr_viol_tol": 1e6,
             "acceptable_dual_inf_tol": 1e10, "acceptable_compl_inf_tol": 1e6, "acceptable_obj_change_tol": 1e20}
    solution = solve_shooting(small_problem, ShootingOptions(start="rest", extra=loose), compiled=False)
    assert solution.status == "Solved_To_Acceptable_Level"
    assert not solution.converged


def test_npz_round_trip(solution, tmp_path):
    path = save_solution(solution, tmp_path / "drop.npz")
    loaded = load_solution(path)
    for name in ("xs", "us", "q", "v"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(solution, name))
    assert loaded.converged and loaded.cost == solution.cost
    assert loaded.problem.fingerprint() == solution.problem.fingerprint()
    for given, read in zip(solution.duals, loaded.duals, strict=True):  # (lam_g, lam_x) for warm starts
        np.testing.assert_array_equal(read, given)
    with np.load(path) as data:
        assert set(data.files) == {"t", "q", "v", "x", "u", "meta", "duals_0", "duals_1"}
        assert data["q"].shape == (41, 7) and data["u"].shape == (40, 4)
    assert not list(tmp_path.glob("*.tmp"))


def test_npz_errors(tmp_path):
    with pytest.raises(TrajectoryFileError, match="file not found"):
        load_solution(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(TrajectoryFileError, match="not a cheetah_ocp trajectory file"):
        load_solution(bad)
    partial = tmp_path / "partial.npz"
    np.savez(partial, t=np.zeros(3))
    with pytest.raises(TrajectoryFileError, match="not a cheetah_ocp trajectory file"):
        load_solution(partial)


def test_full_state_is_a_free_fall(solution, small_problem):
    """The lifted 7-DoF trajectory is what Pinocchio's own dynamics do: the optimal torques
    rolled out through ``pinocchio.aba`` from its first state give its root path (x, z and
    their rates), and along that independent rollout the COM falls with g from rest."""
    import pinocchio as pin

    model = small_problem.model.model
    data = model.createData()
    q_sim, v_sim = rollout(small_problem.model, solution.q[0], solution.v[0], solution.us, small_problem.dt)
    np.testing.assert_allclose(q_sim[:, :2], solution.q[:, :2], atol=1e-9)
    np.testing.assert_allclose(v_sim[:, :2], solution.v[:, :2], atol=1e-7)
    assert np.ptp(solution.q[:, 1]) > 1e-3  # the root does move (it falls 7.8 mm in 40 ms)
    t = solution.t
    for k in range(len(t)):
        com = pin.centerOfMass(model, data, q_sim[k], v_sim[k])
        np.testing.assert_allclose(com[[0, 2]], [0.0, -0.5 * 9.81 * t[k] ** 2], atol=1e-9)
        np.testing.assert_allclose(data.vcom[0][[0, 2]], [0.0, -9.81 * t[k]], atol=1e-8)


def test_options_the_backend_refuses_are_a_solver_error(planar_model):
    problem = Problem(model=planar_model, horizon=0.02, dt=0.002)
    with pytest.raises(SolverError, match=r"ipopt refused its options: .*No such IPOPT option: bogus_option"):
        solve_shooting(problem, ShootingOptions(extra={"bogus_option": 1}), compiled=False)


def test_a_backend_that_raises_is_a_solver_failed_error(planar_model, monkeypatch):
    """A backend that raises inside CasADi (FATROP did on a pitch rate of 1e300 rad/s, which a Problem
    now refuses): no solution comes back, and the error says so in one line, the backend's reason last."""
    problem = Problem(model=planar_model, horizon=0.02, dt=0.002, x0=standing_state(0.5))

    def raising(self, options):
        def call(**args):
            raise RuntimeError(".../casadi/core/function.cpp:1432: Error in Function::call for 'solver' "
                               "[FatropInterface]\n\n  .../fatrop_interface.cpp:300: An exception was raised.\n")
        return call

    monkeypatch.setattr(ShootingNLP, "solver", raising)
    with pytest.raises(SolverFailedError, match="fatrop raised an error, no solution") as info:
        solve_shooting(problem, ShootingOptions(backend="fatrop", start="rest"), compiled=False)
    assert str(info.value).endswith(": .../fatrop_interface.cpp:300: An exception was raised.")
    assert "\n" not in str(info.value)
