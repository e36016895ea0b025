"""The Riccati stage without a box (the interior point's): the LQ stage's policy and value function."""

import numpy as np
import pytest

from cheetah_ocp.riccati import riccati_stage

NX, NU = 10, 4
NZ = NX + NU


def _stage_inputs(rng: np.random.Generator, definite: bool = True) -> tuple:
    """A random next value function, Jacobian, gap, gradient and Hessian of one stage."""
    A = rng.standard_normal((NX, NX))
    Vxx = A @ A.T
    Vx = rng.standard_normal(NX)
    F = np.hstack([np.eye(NX), np.zeros((NX, NU))]) + 0.3 * rng.standard_normal((NX, NZ))
    gap = 0.1 * rng.standard_normal(NX)
    lz = rng.standard_normal(NZ)
    h_diag = rng.uniform(0.5, 2.0, NZ)
    B = 0.2 * rng.standard_normal((NZ, NZ))
    curvature = B + B.T
    if not definite:
        curvature[NX:, NX:] -= 50.0 * np.eye(NU)
    rows, cols = np.triu_indices(NZ)
    order = np.lexsort((rows, cols))  # column-major upper triangle
    return (np.concatenate([Vx, Vxx.ravel()]), F, gap, lz, h_diag, curvature[rows[order], cols[order]],
            np.concatenate([np.full(NU, -np.inf), np.full(NU, np.inf)])), (Vx, Vxx, F, gap, lz, h_diag, curvature)


@pytest.mark.parametrize("reg", [0.0, 0.3])
def test_free_stage_is_the_lq_stage_dynamic_programming(reg):
    """Policy and value function equal the dense formulas of one LQ stage, and the boxed stage's at reg = 0."""
    free, boxed = riccati_stage(NX, NU, None), riccati_stage(NX, NU, 0)
    rng = np.random.default_rng(11)
    for _ in range(10):
        inputs, (Vx, Vxx, F, gap, lz, h_diag, curvature) = _stage_inputs(rng)
        lam = Vx + Vxx @ gap
        Qzz = np.diag(h_diag) + curvature + F.T @ Vxx @ F
        Qz = lz + F.T @ lam
        Qxx, Qux, Quu, Qx, Qu = Qzz[:NX, :NX], Qzz[NX:, :NX], Qzz[NX:, NX:], Qz[:NX], Qz[NX:]
        H = Quu + reg * np.eye(NU)
        K, k = -np.linalg.solve(H, Qux), -np.linalg.solve(H, Qu)
        out = [np.asarray(o) for o in free(*inputs, reg)]
        V_prev = out[0].ravel()
        scale = np.abs(Qzz).max()
        np.testing.assert_allclose(out[1].ravel(), k, atol=1e-12 * max(1.0, np.abs(k).max()))
        np.testing.assert_allclose(out[2], K, atol=1e-12 * max(1.0, np.abs(K).max()))
        np.testing.assert_allclose(V_prev[:NX], Qx - Qux.T @ np.linalg.solve(H, Qu), atol=1e-11 * scale)
        Vxx_prev = V_prev[NX:].reshape(NX, NX)
        np.testing.assert_allclose(Vxx_prev, Qxx - Qux.T @ np.linalg.solve(H, Qux), atol=1e-11 * scale)
        np.testing.assert_array_equal(Vxx_prev, Vxx_prev.T)
        pivots = np.diag(np.linalg.cholesky(H)) ** 2
        assert out[3].ravel()[0] == pytest.approx(pivots.min(), rel=1e-10)
        if reg == 0.0:  # without regularisation the boxed stage's formulas are the same stage
            for a, b in zip(out[:3], boxed(*inputs, reg)[:3], strict=True):
                np.testing.assert_allclose(a, np.asarray(b), atol=1e-11 * scale)


def test_free_stage_flags_an_indefinite_stage():
    """A Q_uu that is not definite gives a non-positive (or NaN) smallest pivot, read as 'not definite'."""
    inputs, _ = _stage_inputs(np.random.default_rng(12), definite=False)
    pivot = np.asarray(riccati_stage(NX, NU, None)(*inputs, 0.0)[3]).ravel()[0]
    assert not pivot > 0


def test_boxed_stage_value_is_its_policys_cost_to_go():
    """With a regularisation and a box that clamps, the boxed stage (DDP's) returns the value of its own
    policy on the stage's unregularised quadratic, ``T' Qzz T`` with ``T = [I; K]`` (not of ``Q_uu + reg I``)."""
    stage = riccati_stage(NX, NU, 6)
    rng = np.random.default_rng(11)
    clamped = 0
    for _ in range(10):
        inputs, (Vx, Vxx, F, gap, lz, h_diag, curvature) = _stage_inputs(rng)
        box = np.concatenate([np.full(NU, -0.5), np.full(NU, 0.5)])
        Qzz = np.diag(h_diag) + curvature + F.T @ Vxx @ F
        Qz = lz + F.T @ (Vx + Vxx @ gap)
        V, k, K, _ = (np.asarray(o) for o in stage(*inputs[:-1], box, 0.3))
        k, V = k.ravel(), V.ravel()
        clamped += int(np.sum(np.isclose(np.abs(k), 0.5)))
        T, t = np.vstack([np.eye(NX), K]), np.concatenate([np.zeros(NX), k])
        np.testing.assert_allclose(V[:NX], T.T @ (Qzz @ t + Qz), rtol=0, atol=1e-10 * np.abs(Qz).max())
        np.testing.assert_allclose(V[NX:].reshape(NX, NX), T.T @ Qzz @ T, rtol=0, atol=1e-10 * np.abs(Qzz).max())
    assert clamped > 0  # the box clamps some feedforwards: the boxed formulas are exercised
