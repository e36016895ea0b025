"""The Riccati stage without a box (the interior point's): the LQ stage's policy and value function;
the sweep over a horizon (``backward_sweep``) against the dense KKT solution of the whole LQ problem."""

import numpy as np
import pytest

from cheetah_ocp.ocp_functions import block_entries, upper_triangle
from cheetah_ocp.riccati import backward_sweep, buffered_sweeps, model_stage, riccati_stage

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


def _upper_dense(upper: np.ndarray, n: int) -> np.ndarray:
    """The symmetric matrices (N, n, n) of stage-wise upper triangles in ``upper_triangle(n)``'s order."""
    rows, cols = upper_triangle(n)
    dense = np.zeros((len(upper), n, n))
    dense[:, rows, cols] = upper
    dense[:, cols, rows] = upper
    return dense


def test_backward_sweep_solves_the_horizons_lq_problem():
    """Over N stages, the sweep's policy rolled out from dx_0 = 0 is the dense KKT solution of
    min sum 1/2 dz' H dz + l' dz + 1/2 dx_N' H_N dx_N + l_N' dx_N s.t. dx_{k+1} = F_k dz_k + f_k,
    and its value gradient at each node is the dense solution's multiplier of the dynamics into it."""
    N = 6
    sweep, rollout = riccati_stage(NX, NU, None).mapaccum(N), model_stage(NX, NU).mapaccum(N)
    riccati, model = buffered_sweeps(sweep, rollout, NX, NU, N)
    rng = np.random.default_rng(5)
    F = np.hstack([np.eye(NX), np.zeros((NX, NU))]) + 0.2 * rng.standard_normal((N, NX, NZ))
    gaps, lz = 0.1 * rng.standard_normal((N, NX)), rng.standard_normal((N, NZ))
    h_diag = rng.uniform(0.5, 2.0, (N, NZ))
    h_upper = 0.05 * rng.standard_normal((N, NZ * (NZ + 1) // 2))
    A = rng.standard_normal((NX, NX))
    lx_N, Hxx_N = rng.standard_normal(NX), A @ A.T + np.eye(NX)
    box = np.hstack([np.full((N, NU), -np.inf), np.full((N, NU), np.inf)])
    lq = backward_sweep(riccati, lx_N, Hxx_N, F.transpose(0, 2, 1), gaps, lz, h_diag, h_upper, box, 0.0)
    assert lq is not None
    dx_next, du = (np.asarray(o).copy() for o in model(np.zeros(NX), F.transpose(0, 2, 1), lq.k, lq.K_t, gaps))

    # dense KKT: variables du_0, then (dx_k, du_k) for k = 1..N-1, then dx_N; dx_0 = 0
    H = np.array([np.diag(d) for d in h_diag]) + _upper_dense(h_upper, NZ)
    n = NU + (N - 1) * NZ + NX
    def z_index(k: int) -> np.ndarray:  # dz_k's columns (dx_0 is not a variable)
        return np.arange(NX, NZ) - NX if k == 0 else NU + (k - 1) * NZ + np.arange(NZ)
    hess, grad = np.zeros((n, n)), np.zeros(n)
    for k in range(N):
        cols, part = z_index(k), slice(NX, NZ) if k == 0 else slice(0, NZ)
        hess[np.ix_(cols, cols)] += H[k][part, part]
        grad[cols] += lz[k][part]
    last = np.arange(n - NX, n)
    hess[np.ix_(last, last)] += Hxx_N
    grad[last] += lx_N
    C, c = np.zeros((N * NX, n)), np.zeros(N * NX)
    for k in range(N):  # dx_{k+1} - F_k dz_k = f_k
        rows = np.arange(k * NX, (k + 1) * NX)
        C[np.ix_(rows, z_index(k))] -= F[k][:, NX:] if k == 0 else F[k]
        C[np.ix_(rows, z_index(k + 1)[:NX] if k + 1 < N else last)] += np.eye(NX)
        c[rows] = gaps[k]
    kkt = np.block([[hess, C.T], [C, np.zeros((N * NX, N * NX))]])
    solution = np.linalg.solve(kkt, np.concatenate([-grad, c]))
    primal, multipliers = solution[:n], solution[n:].reshape(N, NX)
    np.testing.assert_allclose(du[0], primal[:NU], atol=1e-10)
    for k in range(1, N):
        np.testing.assert_allclose(dx_next[k - 1], primal[z_index(k)][:NX], atol=1e-10)
        np.testing.assert_allclose(du[k], primal[z_index(k)][NX:], atol=1e-10)
    np.testing.assert_allclose(dx_next[-1], primal[last], atol=1e-10)
    # the multiplier of the dynamics into node k+1 is -(Vx + Vxx dx) there (the stationarity of dx_{k+1})
    costate = lq.Vx[1:] + (lq.Vxx[1:] @ dx_next[:, :, None])[:, :, 0]
    np.testing.assert_allclose(costate, -multipliers, atol=1e-9)
    np.testing.assert_array_equal(lq.Vx[N], lx_N)

    worse = h_diag.copy()
    worse[3, NX:] = -50.0  # a stage whose Q_uu is not definite
    assert backward_sweep(riccati, lx_N, Hxx_N, F.transpose(0, 2, 1), gaps, lz, worse, h_upper, box, 0.0) is None


def test_block_entries_place_a_diagonal_block():
    """Adding M[:, rows, cols] at block_entries's indices of stage-wise upper triangles adds M on the block."""
    rng = np.random.default_rng(3)
    block = slice(2, 6)
    M = rng.standard_normal((5, 4, 4))
    M = M + M.transpose(0, 2, 1)
    upper = np.zeros((5, NZ * (NZ + 1) // 2))
    entries, rows, cols = block_entries(NZ, block)
    upper[:, entries] += M[:, rows, cols]
    expected = np.zeros((5, NZ, NZ))
    expected[:, block, block] = M
    np.testing.assert_array_equal(_upper_dense(upper, NZ), expected)
