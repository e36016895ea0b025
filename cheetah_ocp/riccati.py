"""The Riccati recursion of multiple shooting, as SX stage Functions to map over a horizon.

Shared by the two Newton-type solvers of the falling-cat problem: ``ddp`` (with
box-constrained feedforwards) and ``interior_point`` (the condensed Newton step of
its barrier problem). For the linear-quadratic problem of one iteration,
``min sum_k 1/2 dz_k' H_k dz_k + l_k' dz_k + 1/2 dx_N' H_N dx_N + l_N' dx_N`` with
``dz_k = [dx_k; du_k]`` and ``dx_{k+1} = F_k dz_k + f_k`` (``f_k`` the gap), a
backward sweep (``riccati_stage``) gives the value function ``V_k`` and the policy
``du_k = k_k + K_k dx_k``; a forward sweep (``model_stage``) rolls the policy out.
Each is one ``mapaccum`` of an SX stage, compiled to C as a whole by the solvers
(``codegen.compiled_mapaccums``), so neither Python nor CasADi's virtual machine runs per
stage; ``Buffered`` evaluates such Functions in place on numpy arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from cheetah_ocp.exceptions import SolverError


def _cholesky(M: ca.SX) -> tuple[ca.SX, list[ca.SX]]:
    """Lower Cholesky factor of a small symmetric SX matrix, and its pivots (positive iff M is definite)."""
    n = M.shape[0]
    L = ca.SX.zeros(n, n)
    pivots = []
    for j in range(n):
        pivot = M[j, j] - sum((L[j, m] ** 2 for m in range(j)), ca.SX(0))
        pivots.append(pivot)
        L[j, j] = ca.sqrt(pivot)
        for i in range(j + 1, n):
            L[i, j] = (M[i, j] - sum((L[i, m] * L[j, m] for m in range(j)), ca.SX(0))) / L[j, j]
    return L, pivots


def _forward_substitution(L: ca.SX, B: ca.SX) -> ca.SX:
    """Solve ``L Y = B``, L lower triangular."""
    Y = ca.SX.zeros(B.shape)
    for i in range(L.shape[0]):
        Y[i, :] = (B[i, :] - sum((L[i, m] * Y[m, :] for m in range(i)), ca.SX.zeros(1, B.shape[1]))) / L[i, i]
    return Y


def _backward_substitution(L: ca.SX, Y: ca.SX) -> ca.SX:
    """Solve ``L' X = Y``, L lower triangular."""
    n = L.shape[0]
    X = ca.SX.zeros(Y.shape)
    for i in reversed(range(n)):
        X[i, :] = (Y[i, :] - sum((L[m, i] * X[m, :] for m in range(i + 1, n)), ca.SX.zeros(1, Y.shape[1]))) / L[i, i]
    return X


def _cholesky_solve(L: ca.SX, B: ca.SX) -> ca.SX:
    """Solve ``L L' X = B`` by substitution, L lower triangular."""
    return _backward_substitution(L, _forward_substitution(L, B))


def _free_set(x: ca.SX, grad: ca.SX, lower: ca.SX, upper: ca.SX) -> ca.SX:
    """1 for the variables of a box QP not held at a bound by their gradient, 0 for the clamped ones."""
    clamped = ca.logic_or(ca.logic_and(x <= lower, grad > 0), ca.logic_and(x >= upper, grad < 0))
    return 1 - clamped


def _masked(H: ca.SX, free: ca.SX) -> ca.SX:
    """``H`` restricted to the free variables, identity on the clamped ones (definite when H is)."""
    return (free @ free.T) * H + ca.diag(1 - free)


def _projected_newton_step(H: ca.SX, g: ca.SX, lower: ca.SX, upper: ca.SX, x: ca.SX, steps: int) -> ca.SX:
    """One iteration of the projected-Newton box QP (Tassa, Mansard and Todorov 2014, Algorithm 3).

    A Newton step on the free variables, then an Armijo search along the projected
    arc over the step lengths 1, 1/2, ..., 2^(1 - steps): the longest acceptable wins.
    """
    grad = g + H @ x
    free = _free_set(x, grad, lower, upper)
    L, _ = _cholesky(_masked(H, free))
    step = -_cholesky_solve(L, free * grad)
    value = 0.5 * ca.dot(x, H @ x) + ca.dot(g, x)
    chosen = x
    for j in reversed(range(steps)):
        candidate = ca.fmin(ca.fmax(x + 0.5**j * step, lower), upper)
        candidate_value = 0.5 * ca.dot(candidate, H @ candidate) + ca.dot(g, candidate)
        chosen = ca.if_else(candidate_value - value <= 0.1 * ca.dot(grad, candidate - x), candidate, chosen)
    return chosen


def _symmetric_product(A: ca.SX, B: ca.SX) -> ca.SX:
    """``A' B`` for a product known to be symmetric: the upper triangle computed, mirrored."""
    n = A.shape[1]
    C = ca.SX.zeros(n, n)
    for j in range(n):
        for i in range(j + 1):
            C[i, j] = C[j, i] = ca.dot(A[:, i], B[:, j])
    return C


def riccati_stage(nx: int, nu: int, box_iter: int | None, line_steps: int = 10) -> ca.Function:
    """One stage of the backward pass, as an SX Function to map backwards over the horizon.

    Inputs: ``V = [V_x'; vec(V_xx')]`` of the next node (nx + nx^2), the dynamics
    Jacobian ``F = dF/dz`` (nx, nz), the gap f (nx), the cost gradient ``l_z`` (nz),
    the diagonal of the cost and barrier Hessian (nz), the upper triangle of the
    dynamics' curvature ``lam' d2F/dz2`` (column-major, zeros for Gauss-Newton), the
    feedforward's box ``[lower; upper]`` (2 nu) [N m] and the regularisation of ``Q_uu``.

    Outputs: V of this node; the feedforward k (nu) and feedback K (nu, nx) of the
    box-QP policy, K zero on clamped rows; ``[min pivot of Q_uu + reg I, largest free
    gradient left in the box QP]``.

    Args:
        nx, nu: state and input dimensions.
        box_iter: projected-Newton iterations of the box QP, from the unconstrained
            solution clipped to the box; None for no box (the input is ignored): the
            unconstrained policy from one Cholesky factor of ``H = Q_uu + reg I`` and
            ``V`` by its Schur complement (``V_xx = Q_xx - Q_ux' H^-1 Q_ux``, the
            regularised problem's value function), with the symmetric products
            computed once: 6.8k instructions a stage (10, 4) against 10.6k
            before (16.0k for the stage with DDP's 6 box-QP iterations, 9.6k with none).
        line_steps: step lengths tried in each iteration's projected line search.
    """
    nz = nx + nu
    V = ca.SX.sym("V", nx + nx * nx)
    F = ca.SX.sym("F", nx, nz)
    gap = ca.SX.sym("f", nx)
    lz = ca.SX.sym("lz", nz)
    h_diag = ca.SX.sym("h_diag", nz)
    h_upper = ca.SX.sym("h_upper", nz * (nz + 1) // 2)
    box = ca.SX.sym("box", 2 * nu)
    reg = ca.SX.sym("reg")
    Vx, Vxx = V[:nx], ca.reshape(V[nx:], nx, nx)
    curvature = ca.SX.zeros(nz, nz)
    index = 0
    for col in range(nz):
        for row in range(col + 1):
            curvature[row, col] = h_upper[index]
            curvature[col, row] = h_upper[index]
            index += 1
    lam = Vx + Vxx @ gap
    Qzz = ca.diag(h_diag) + curvature + _symmetric_product(F, Vxx @ F)
    Qz = lz + F.T @ lam
    Qxx, Qux, Quu = Qzz[:nx, :nx], Qzz[nx:, :nx], Qzz[nx:, nx:]
    Qx, Qu = Qz[:nx], Qz[nx:]
    H = Quu + reg * ca.SX.eye(nu)
    L, pivots = _cholesky(H)
    if box_iter is None:
        Y = _forward_substitution(L, ca.horzcat(Qux, Qu))  # L^-1 [Q_ux, Q_u]
        gains = -_backward_substitution(L, Y)  # [K, k]
        K, k = gains[:, :nx], gains[:, nx]
        Vx_new = Qx - Y[:, :nx].T @ Y[:, nx]
        Vxx_new = Qxx - _symmetric_product(Y[:, :nx], Y[:, :nx])
        flags = ca.vertcat(ca.mmin(ca.vertcat(*pivots)), 0)
    else:
        lower, upper = box[:nu], box[nu:]
        k = ca.fmin(ca.fmax(-_cholesky_solve(L, Qu), lower), upper)
        for _ in range(box_iter):
            k = _projected_newton_step(H, Qu, lower, upper, k, line_steps)
        grad = Qu + H @ k
        free = _free_set(k, grad, lower, upper)
        L_free, _ = _cholesky(_masked(H, free))
        K = -_cholesky_solve(L_free, free * Qux)  # rows of clamped inputs: zero
        Vx_new = Qx + K.T @ (Quu @ k) + K.T @ Qu + Qux.T @ k
        Vxx_new = Qxx + K.T @ Quu @ K + K.T @ Qux + Qux.T @ K
        Vxx_new = 0.5 * (Vxx_new + Vxx_new.T)
        flags = ca.vertcat(ca.mmin(ca.vertcat(*pivots)), ca.mmax(ca.fabs(free * grad)))
    return ca.Function("riccati_stage", [V, F, gap, lz, h_diag, h_upper, box, reg],
                       [ca.vertcat(Vx_new, ca.vec(Vxx_new)), k, K, flags],
                       ["V", "F", "f", "lz", "h_diag", "h_upper", "box", "reg"], ["V_prev", "k", "K", "flags"])


def model_stage(nx: int, nu: int) -> ca.Function:
    """One stage of the LQ model's step: ``du = k + K s``, ``s_next = F [s; du] + f``.

    Inputs ``(s, F, k, K, f)``, outputs ``(s_next, du)``; mapped forwards from ``s_0 = 0``.
    """
    s, gap, k = ca.SX.sym("s", nx), ca.SX.sym("f", nx), ca.SX.sym("k", nu)
    F, K = ca.SX.sym("F", nx, nx + nu), ca.SX.sym("K", nu, nx)
    du = k + K @ s
    return ca.Function("riccati_model", [s, F, k, K, gap], [F @ ca.vertcat(s, du) + gap, du],
                       ["s", "F", "k", "K", "f"], ["s_next", "du"])


class Buffered:
    """A CasADi Function evaluated in place on numpy arrays through ``Function.buffer``.

    A few microseconds of overhead per call, against tens for a regular call.
    Arrays are C-ordered: an (n, m) CasADi matrix horizontally repeated over N
    stages is an (N, m, n) array, each stage's matrix transposed.
    """

    def __init__(self, function: ca.Function, inputs: list[tuple[int, ...]], outputs: list[tuple[int, ...]]) -> None:
        self._buffer, self._eval = function.buffer()
        self.inputs = [np.zeros(shape) for shape in inputs]
        self.outputs = [np.zeros(shape) for shape in outputs]
        for i, array in enumerate(self.inputs):
            if array.size != function.nnz_in(i):
                raise SolverError(f"{function.name()}: input {i} has {function.nnz_in(i)} entries, not {array.size}")
            self._buffer.set_arg(i, memoryview(array))
        for i, array in enumerate(self.outputs):
            if array.size != function.nnz_out(i):
                raise SolverError(f"{function.name()}: output {i} has {function.nnz_out(i)} entries, not {array.size}")
            self._buffer.set_res(i, memoryview(array))

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        """Copy the inputs into the buffers, evaluate, return the output buffers (overwritten by the next call)."""
        for array, value in zip(self.inputs, args, strict=True):
            array[...] = value
        self._eval()
        return self.outputs


def buffered_sweeps(sweep: ca.Function, rollout: ca.Function, nx: int, nu: int,
                    N: int) -> tuple[Buffered, Buffered]:
    """The backward sweep and the linear rollout over N stages, evaluated in place.

    Args:
        sweep, rollout: the mapaccums over N stages of a ``riccati_stage`` and a
            ``model_stage`` (``codegen.compiled_mapaccums``, compiled or not).
        nx, nu: state and input dimensions; N: number of stages.

    Returns:
        ``riccati(V_N, F', f, l_z, h_diag, h_upper, box, reg)`` over the stages in reverse
        order (inputs (nx + nx^2,), (N, nz, nx), (N, nx), (N, nz), (N, nz), (N, nz (nz+1)/2),
        (N, 2 nu), (N,); outputs V (N, nx + nx^2), k (N, nu), K' (N, nx, nu), flags (N, 2)),
        and ``model(s_0, F', k, K', f)`` forwards (outputs s_{k+1} (N, nx), du (N, nu)).
    """
    nz = nx + nu
    n_upper = nz * (nz + 1) // 2
    return (Buffered(sweep, [(nx + nx * nx,), (N, nz, nx), (N, nx), (N, nz), (N, nz), (N, n_upper), (N, 2 * nu), (N,)],
                     [(N, nx + nx * nx), (N, nu), (N, nx, nu), (N, 2)]),
            Buffered(rollout, [(nx,), (N, nz, nx), (N, nu), (N, nx, nu), (N, nx)], [(N, nx), (N, nu)]))


@dataclass(frozen=True)
class LQSolution:
    """The backward sweep's result, in stage order: the policy ``du_k = k_k + K_k dx_k`` and the value function."""

    k: np.ndarray  # (N, nu)
    K_t: np.ndarray  # (N, nx, nu): the gains transposed
    Vx: np.ndarray  # (N+1, nx): the value function's gradient at nodes 0..N (the terminal cost's at N)
    Vxx: np.ndarray  # (N+1, nx, nx): its Hessian
    box_residual: float  # the largest free gradient the box QPs left


def backward_sweep(riccati: Buffered, lx_N: np.ndarray, Hxx_N: np.ndarray, jac_t: np.ndarray, gaps: np.ndarray,
                   lz: np.ndarray, h_diag: np.ndarray, h_upper: np.ndarray, box: np.ndarray,
                   reg: float) -> LQSolution | None:
    """Solve one iteration's LQ problem by ``buffered_sweeps``' backward sweep; None where it is not definite.

    The stages' terms are given in stage order (the sweep runs them reversed): the
    terminal cost's gradient ``lx_N`` (nx,) and Hessian ``Hxx_N`` (nx, nx), the dynamics'
    Jacobians transposed ``jac_t`` (N, nz, nx) and gaps (N, nx), the cost's gradients
    ``lz`` (N, nz), Hessian diagonals ``h_diag`` (N, nz) and upper triangles ``h_upper``
    (N, nz (nz+1)/2), the feedforwards' box ``[lower, upper]`` (N, 2 nu) and the
    regularisation added to every stage's ``Q_uu``. None when a stage's ``Q_uu`` is not
    definite or the value function is not finite.
    """
    V_rev, k_rev, K_rev, flags = riccati(np.concatenate([lx_N, Hxx_N.ravel()]), jac_t[::-1], gaps[::-1], lz[::-1],
                                         h_diag[::-1], h_upper[::-1], box[::-1], reg)
    if not (np.all(flags[:, 0] > 0) and np.all(np.isfinite(V_rev))):
        return None
    N, nx = gaps.shape
    Vx, Vxx = np.empty((N + 1, nx)), np.empty((N + 1, nx, nx))
    Vx[N], Vxx[N] = lx_N, Hxx_N
    Vx[:N], Vxx[:N] = V_rev[::-1, :nx], V_rev[::-1, nx:].reshape(N, nx, nx)
    return LQSolution(k=k_rev[::-1].copy(), K_t=K_rev[::-1].copy(), Vx=Vx, Vxx=Vxx,
                      box_residual=float(flags[:, 1].max()))
