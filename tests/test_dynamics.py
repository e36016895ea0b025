"""CasADi dynamics against Pinocchio; derivatives; RK4 conserves angular momentum to O(dt^4)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from cheetah_ocp.dynamics import (
    MIDPOINT_TABLEAU,
    RK4_TABLEAU,
    FallingCatDynamics,
    RigidBodyDynamics,
    explicit_rk_derivatives,
    falling_cat_dynamics,
    rk4,
)
from cheetah_ocp.model import PlanarModel

N_STATES = 200
# Hessian of lambda^T step(x, u, dt) w.r.t. (x, u): 130,628 SX instructions measured
# (casadi 3.8.2, hardware model); the bound catches graph blow-ups, not small changes.
HESSIAN_INSTRUCTIONS_MAX = 196_000


@pytest.fixture(scope="module", params=["hardware", "paper"])
def variant_model(request, planar_model, paper_model) -> PlanarModel:
    return planar_model if request.param == "hardware" else paper_model


@pytest.fixture(scope="module")
def dynamics(variant_model) -> FallingCatDynamics:
    return falling_cat_dynamics(variant_model)


def _symmetric(M: np.ndarray) -> np.ndarray:
    return np.triu(M) + np.triu(M, 1).T


def _random_q(rng, nq: int) -> np.ndarray:
    return np.concatenate([rng.uniform(-1.0, 1.0, 2), rng.uniform(-np.pi, np.pi, nq - 2)])


def _random_x(rng) -> np.ndarray:
    """x = [pitch, pitch rate, q (4), qdot (4)]."""
    return np.concatenate([[rng.uniform(-np.pi, np.pi), rng.uniform(-8.0, 8.0)],
                           rng.uniform(-2.6, 2.6, 4), rng.uniform(-20.0, 20.0, 4)])


def _vec(value) -> np.ndarray:
    return np.asarray(value, dtype=float).ravel()


def test_rigid_body_matches_pinocchio(variant_model):
    """aba, rnea, crba at random states, the planar root included (armature in hardware)."""
    model = variant_model.model
    assert model.armature.any() == (variant_model.variant == "hardware")
    data = model.createData()
    rigid = RigidBodyDynamics(model)
    rng = np.random.default_rng(0)
    for _ in range(N_STATES):
        q, v = _random_q(rng, model.nq), rng.uniform(-10.0, 10.0, model.nv)
        tau, a = rng.uniform(-30.0, 30.0, model.nv), rng.uniform(-50.0, 50.0, model.nv)
        np.testing.assert_allclose(_vec(rigid.aba(q, v, tau)), pin.aba(model, data, q, v, tau), rtol=0, atol=1e-9)
        np.testing.assert_allclose(_vec(rigid.rnea(q, v, a)), pin.rnea(model, data, q, v, a), rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.asarray(rigid.crba(q)), _symmetric(pin.crba(model, data, q)),
                                   rtol=0, atol=1e-9)


def test_rigid_body_matches_pinocchio_on_a_random_chain():
    """aba, rnea, crba on a chain of every joint type the module takes (revolute and prismatic about
    the axes and unaligned), with random placements, inertias and armature: the package's two models
    place every joint without rotation, so a placement's rotation or order would not show there."""
    rng = np.random.default_rng(1)
    pin.seed(1)
    model = pin.Model()
    joints = [pin.JointModelRX(), pin.JointModelPY(), pin.JointModelRevoluteUnaligned(*rng.normal(size=3)),
              pin.JointModelPrismaticUnaligned(*rng.normal(size=3)), pin.JointModelRZ(), pin.JointModelPX()]
    parent = 0
    for k, joint in enumerate(joints):
        parent = model.addJoint(parent, joint, pin.SE3.Random(), f"j{k}")
        model.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Random())
    model.armature = rng.uniform(0.0, 0.1, model.nv)
    data = model.createData()
    rigid = RigidBodyDynamics(model)
    for _ in range(N_STATES):
        q, v = rng.uniform(-2.0, 2.0, model.nq), rng.uniform(-3.0, 3.0, model.nv)
        tau, a = rng.uniform(-5.0, 5.0, model.nv), rng.uniform(-5.0, 5.0, model.nv)
        np.testing.assert_allclose(_vec(rigid.aba(q, v, tau)), pin.aba(model, data, q, v, tau), rtol=0, atol=1e-9)
        np.testing.assert_allclose(_vec(rigid.rnea(q, v, a)), pin.rnea(model, data, q, v, a), rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.asarray(rigid.crba(q)), _symmetric(pin.crba(model, data, q)),
                                   rtol=0, atol=1e-9)


def test_free_fall_matches_pinocchio(variant_model, dynamics):
    """f's pitch and joint accelerations equal pinocchio.aba's under gravity, at any root
    position, translational velocity and pitch: in uniform gravity only the COM feels it."""
    model = variant_model.model
    data = model.createData()
    rng = np.random.default_rng(0)
    for _ in range(N_STATES):
        x, u = _random_x(rng), rng.uniform(-30.0, 30.0, 4)
        root, root_rate = rng.uniform(-2.0, 2.0, 2), rng.uniform(-5.0, 5.0, 2)
        q = np.concatenate([root, x[[0]], x[2:6]])
        v = np.concatenate([root_rate, x[[1]], x[6:]])
        a = pin.aba(model, data, q, v, np.concatenate([np.zeros(3), u]))
        xdot = _vec(dynamics.f(x, u))
        np.testing.assert_array_equal(xdot[[0, 2, 3, 4, 5]], x[[1, 6, 7, 8, 9]])
        np.testing.assert_allclose(xdot[1], a[2], rtol=0, atol=1e-9)
        np.testing.assert_allclose(xdot[6:], a[3:], rtol=0, atol=1e-9)


def test_f_jacobians_match_aba_derivatives(variant_model, dynamics):
    model = variant_model.model
    data = model.createData()
    x, u = ca.SX.sym("x", 10), ca.SX.sym("u", 4)
    xdot = dynamics.f(x, u)
    jac = ca.Function("f_jacobians", [x, u], [ca.jacobian(xdot, x), ca.jacobian(xdot, u)])
    state = [2, 3, 4, 5, 6]  # pitch and joints in the 7-dof model
    rng = np.random.default_rng(0)
    for _ in range(N_STATES // 4):
        xv, uv = _random_x(rng), rng.uniform(-30.0, 30.0, 4)
        q = np.concatenate([[0.0, 0.0], xv[[0]], xv[2:6]])
        v = np.concatenate([[0.0, 0.0], xv[[1]], xv[6:]])
        ddq_dq, ddq_dv, minv = pin.computeABADerivatives(model, data, q, v, np.concatenate([np.zeros(3), uv]))
        # x = [pitch, pitch rate, q, qdot], xdot = [pitch rate, pitch acc, qdot, qddot].
        positions, rates = [0, 2, 3, 4, 5], [1, 6, 7, 8, 9]
        accelerations = [1, 6, 7, 8, 9]
        expected_x = np.zeros((10, 10))
        expected_x[[0, 2, 3, 4, 5], rates] = 1.0
        expected_x[np.ix_(accelerations, positions)] = ddq_dq[np.ix_(state, state)]
        expected_x[np.ix_(accelerations, rates)] = ddq_dv[np.ix_(state, state)]
        expected_u = np.zeros((10, 4))
        expected_u[accelerations, :] = minv[np.ix_(state, [3, 4, 5, 6])]
        jx, ju = (np.asarray(m) for m in jac(xv, uv))
        np.testing.assert_allclose(jx, expected_x, rtol=0, atol=1e-6)
        np.testing.assert_allclose(ju, expected_u, rtol=0, atol=1e-6)


def test_step_jacobian_finite_differences(dynamics):
    x, u = ca.SX.sym("x", 10), ca.SX.sym("u", 4)
    dt = 1e-3
    z = ca.vertcat(x, u)
    jac = ca.Function("step_jacobian", [x, u], [ca.jacobian(dynamics.step(x, u, dt), z)])
    rng = np.random.default_rng(0)
    h = 1e-6
    for _ in range(10):
        zv = np.concatenate([_random_x(rng), rng.uniform(-30.0, 30.0, 4)])
        fd = np.zeros((10, 14))
        for j in range(14):
            e = np.zeros(14)
            e[j] = h
            plus, minus = (_vec(dynamics.step((zv + s * e)[:10], (zv + s * e)[10:], dt)) for s in (1, -1))
            fd[:, j] = (plus - minus) / (2 * h)
        exact = np.asarray(jac(zv[:10], zv[10:]))
        assert np.linalg.norm(fd - exact, np.inf) <= 1e-6 * np.linalg.norm(exact, np.inf)


# Smooth torques: per pair a sum of three sinusoids, 20-40 rad/s, |amplitudes| summing to
# AMPLITUDE. The paper variant has no rotor inertia: 10 N m drives its legs past 150 rad/s
# (far beyond the 26-40 rad/s joint limits), so it gets 2 N m, which keeps them near 40 rad/s.
AMPLITUDE = {"hardware": 10.0, "paper": 2.0}
HORIZON = 0.5


def _angular_momentum(model: pin.Model, data: pin.Data, x: np.ndarray) -> float:
    """Centroidal angular momentum about y [kg m^2/s], with the root at the origin and at rest.

    The angular momentum about the COM is invariant to a uniform translation of the
    system and to adding a uniform velocity w to all bodies: sum m_i (r_i - c) x w = 0.
    In the planar model a root position and translational velocity are exactly such a
    translation and uniform velocity, so the 10-state x determines it.
    """
    q = np.concatenate([[0.0, 0.0], x[[0]], x[2:6]])
    v = np.concatenate([[0.0, 0.0], x[[1]], x[6:]])
    return float(pin.computeCentroidalMomentum(model, data, q, v).angular[1])


def _momentum_drift(dynamics: FallingCatDynamics, model: pin.Model, x0, torque, dt: float) -> float:
    data = model.createData()
    x, momentum0, drift = x0.copy(), _angular_momentum(model, data, x0), 0.0
    for k in range(round(HORIZON / dt)):
        x = _vec(dynamics.step(x, torque(k * dt), dt))
        drift = max(drift, abs(_angular_momentum(model, data, x) - momentum0))
    return drift


@pytest.mark.parametrize("torques", ["zero", "sinusoids"])
def test_rk4_conserves_angular_momentum(variant_model, dynamics, torques):
    """Internal torques conserve the angular momentum about the COM; RK4 (order 4)
    drifts by O(dt^4): halving dt divides the drift by about 16."""
    rng = np.random.default_rng(0)
    x0 = np.concatenate([[rng.uniform(-1.0, 1.0), rng.uniform(2.0, 4.0)],
                         rng.uniform(-1.0, 1.0, 4), rng.uniform(-3.0, 3.0, 4)])
    amplitudes = rng.uniform(-1.0, 1.0, (4, 3))
    amplitudes *= AMPLITUDE[variant_model.variant] / np.abs(amplitudes).sum(axis=1, keepdims=True)
    omegas, phases = rng.uniform(20.0, 40.0, (4, 3)), rng.uniform(0.0, 2 * np.pi, (4, 3))

    def torque(t: float) -> np.ndarray:
        if torques == "zero":
            return np.zeros(4)
        return (amplitudes * np.sin(omegas * t + phases)).sum(axis=1)

    model = variant_model.model
    assert _angular_momentum(model, model.createData(), x0) > 1.0  # a real rotation
    coarse = _momentum_drift(dynamics, model, x0, torque, 1e-3)
    fine = _momentum_drift(dynamics, model, x0, torque, 0.5e-3)
    print(f"{variant_model.variant} {torques}: drift {coarse:.3e} (1 ms), {fine:.3e} (0.5 ms), "
          f"ratio {coarse / fine:.2f}")
    assert coarse <= 1e-6
    assert 10.0 <= coarse / fine <= 24.0


def test_step_hessian_stays_compact(planar_model):
    """The exact Hessian of lambda^T step(x, u, dt) w.r.t. (x, u): an SX graph of bounded
    size that evaluates, is symmetric and matches differences of the gradient."""
    dynamics = falling_cat_dynamics(planar_model)
    x, u, lam, dt = ca.SX.sym("x", 10), ca.SX.sym("u", 4), ca.SX.sym("lam", 10), ca.SX.sym("dt")
    z = ca.vertcat(x, u)
    lagrangian = ca.dot(lam, dynamics.step(x, u, dt))
    hessian, gradient = ca.hessian(lagrangian, z)
    H = ca.Function("H", [x, u, lam, dt], [hessian])
    G = ca.Function("G", [x, u, lam, dt], [gradient])
    n = H.n_instructions()
    print(f"Hessian of lambda^T step: {n} instructions")
    assert n <= HESSIAN_INSTRUCTIONS_MAX

    rng = np.random.default_rng(0)
    zv, lv = np.concatenate([_random_x(rng), rng.uniform(-30.0, 30.0, 4)]), rng.normal(size=10)
    hv = np.asarray(H(zv[:10], zv[10:], lv, 1e-3))
    assert np.isfinite(hv).all()
    np.testing.assert_allclose(hv, hv.T, rtol=0, atol=1e-9 * np.abs(hv).max())
    h, fd = 1e-6, np.zeros((14, 14))
    for j in range(14):
        e = np.zeros(14)
        e[j] = h
        plus, minus = (_vec(G((zv + s * e)[:10], (zv + s * e)[10:], lv, 1e-3)) for s in (1, -1))
        fd[:, j] = (plus - minus) / (2 * h)
    assert np.linalg.norm(fd - hv, np.inf) <= 1e-5 * np.linalg.norm(hv, np.inf)


@pytest.mark.parametrize("scheme", ["rk4", "midpoint"])
def test_explicit_rk_derivatives_are_casadis_of_the_composed_step(dynamics, scheme):
    """The chain rule through the stages gives the step, its Jacobian and the Hessian of
    ``lam' F`` that CasADi's differentiation of the composed step gives, to rounding, and in
    fewer instructions (RK4: 59k for the Hessian against 130k)."""
    f, dt = dynamics.f, 1e-3
    x, u, lam = ca.SX.sym("x", 10), ca.SX.sym("u", 4), ca.SX.sym("lam", 10)
    z = ca.vertcat(x, u)
    tableau, composed = ((RK4_TABLEAU, rk4(f, x, u, dt)) if scheme == "rk4" else
                         (MIDPOINT_TABLEAU, x + dt * f(x + 0.5 * dt * f(x, u), u)))
    step, jac, hess = explicit_rk_derivatives(f, x, u, lam, dt, tableau)
    ours = ca.Function("ours", [x, u, lam], [step, jac, hess], {"cse": True})
    ours_hess = ca.Function("ours_hess", [x, u, lam], [hess], {"cse": True})
    theirs = ca.Function("theirs", [x, u, lam], [composed, ca.jacobian(composed, z),
                                                 ca.hessian(ca.dot(lam, composed), z)[0]])
    theirs_hess = ca.Function("theirs_hess", [x, u, lam], [ca.hessian(ca.dot(lam, composed), z)[0]])
    assert ours_hess.n_instructions() < 0.6 * theirs_hess.n_instructions()
    rng = np.random.default_rng(5)
    for _ in range(5):
        args = (_random_x(rng), rng.uniform(-30.0, 30.0, 4), rng.normal(size=10))
        for mine, reference in zip(ours(*args), theirs(*args), strict=True):
            mine, reference = np.asarray(ca.densify(mine)), np.asarray(ca.densify(reference))
            np.testing.assert_allclose(mine, reference, rtol=0, atol=1e-12 * max(1.0, np.abs(reference).max()))
