"""Multiple-shooting DDP of the falling-cat problem: iLQR or exact DDP, box torques, relaxed barriers.

The alternative to the Ipopt transcription (``shooting``), in the spirit of the
paper's solver (Li et al.'s multiple-shooting DDP with a relaxed barrier):

- States and torques are both iterates. The gaps ``f_k = F(x_k, u_k) - x_{k+1}``
  enter the backward pass (the next value's gradient is taken at the predicted
  state, ``V_x' + V_xx' f_k``) and the forward pass closes them by a factor
  ``1 - alpha`` (Crocoddyl's FDDP rule): ``x_{k+1} = F(x_k, u_k) - (1 - alpha) f_k``.
  A full step leaves a dynamically feasible trajectory.
- Joint limits: a relaxed log barrier on each bound, ``-mu log d`` for
  ``d >= delta``, its C2 quadratic extension below ``delta`` (Hauser; Feller and
  Ebenbauer), weighted by dt at every node. ``mu`` follows a decreasing schedule;
  ``delta`` shrinks with it, so that the final iterate may cross a bound only by a
  negligible amount and sits within ``mu`` of the constrained optimum.
- Torque limits: Box-DDP (Tassa, Mansard and Todorov 2014): each stage's feedforward
  solves the box QP of its ``Q_uu`` by projected Newton; the feedback rows of
  clamped torques are zero. The forward pass clips torques to the box.
- Second order of the dynamics: Gauss-Newton (iLQR) by default; ``hessian="exact"``
  adds the Hessian of ``lambda' F`` with ``lambda = V_x' + V_xx' f_k``, evaluated at
  each stage of the backward pass (true DDP).
- Levenberg-Marquardt regularisation of ``Q_uu``, backtracking line search on the
  cost plus barrier, accepted against the model's prediction.

The dynamics Jacobians of all stages come from one mapped CasADi call per
iteration; the per-stage calls of the forward pass (and of the exact Hessian) go
through CasADi's low-overhead ``Function.buffer`` interface.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np
from scipy.linalg import lapack

from cheetah_ocp.exceptions import SolverError
from cheetah_ocp.ocp_functions import OcpFunctions, build_ocp_functions
from cheetah_ocp.problem import Problem
from cheetah_ocp.trajectory import Solution, evaluate

Hessian = Literal["gauss_newton", "exact"]
_JOINTS = slice(2, 6)  # joint angles in the state


@dataclass(frozen=True)
class DDPOptions:
    """Options of the DDP solve.

    Attributes:
        max_iter: iteration cap (one backward pass and one line search each).
        tol: stopping tolerance on the model's expected decrease of a full step,
            relative to ``1 + |cost|``.
        defect_tol: largest gap ``|F(x_k, u_k) - x_{k+1}|`` at convergence [rad, rad/s].
        mu_init: initial barrier weight, from scratch [cost / s].
        mu_warm: initial barrier weight when a guess is given [cost / s].
        mu_final: final barrier weight; convergence is declared only there [cost / s].
        mu_factor: linear factor of the barrier decrease; the update is
            ``mu <- max(mu_final, min(mu_factor mu, mu^1.5))``.
        mu_kappa: the barrier weight is decreased once the expected decrease is
            below ``mu_kappa`` times the barrier's duality measure (``mu`` times the
            number of bounds times the horizon).
        barrier_delta: the barrier is quadratic below ``delta = barrier_delta * mu``
            [rad per (cost / s)].
        hessian: ``"gauss_newton"`` (iLQR) or ``"exact"`` (DDP, with the dynamics'
            second-order term).
        reg_init: initial Levenberg-Marquardt regularisation of ``Q_uu``.
        reg_min, reg_max: its bounds; the solve stops when it exceeds ``reg_max``.
        reg_factor: its increase on a non-positive ``Q_uu`` or a failed line
            search, and its decrease on an accepted step.
        exact_reg_max: with ``hessian="exact"``, an iteration that would need more
            regularisation than this drops the dynamics' curvature (Gauss-Newton)
            and restarts from the regularisation it began with.
        alpha_min: smallest line-search step; steps are halved from 1.
        armijo: a step is accepted when the actual decrease is at least this
            fraction of the predicted one.
        accept_increase: while gaps remain, a step predicted to increase the
            cost is accepted when the increase is below this multiple of the
            prediction.
        box_qp_iter: iteration cap of each stage's projected-Newton box QP.
        threads: threads over which the stage Jacobians are evaluated.
        verbose: print one line per iteration.
    """

    max_iter: int = 500
    tol: float = 1e-8
    defect_tol: float = 1e-8
    mu_init: float = 1e-1
    mu_warm: float = 1e-4
    mu_final: float = 1e-8
    mu_factor: float = 0.2
    mu_kappa: float = 10.0
    barrier_delta: float = 1e-2
    hessian: Hessian = "gauss_newton"
    reg_init: float = 1e-6
    reg_min: float = 1e-9
    reg_max: float = 1e6
    reg_factor: float = 10.0
    exact_reg_max: float = 1e-3
    alpha_min: float = 1e-3
    armijo: float = 1e-4
    accept_increase: float = 2.0
    box_qp_iter: int = 30
    threads: int = 1
    verbose: bool = False

    def __post_init__(self) -> None:
        if self.hessian not in ("gauss_newton", "exact"):
            raise SolverError(f"unknown hessian '{self.hessian}' (expected gauss_newton or exact)")
        if not 0 < self.mu_final <= min(self.mu_init, self.mu_warm):
            raise SolverError("barrier weights must satisfy 0 < mu_final <= mu_init, mu_warm")
        if not 0 < self.mu_factor < 1:
            raise SolverError(f"mu_factor must be in (0, 1), got {self.mu_factor}")
        if self.max_iter < 0 or self.threads < 1:
            raise SolverError("max_iter must be non-negative and threads positive")


def relaxed_log_barrier(d: np.ndarray, delta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The relaxed log barrier of distances to a bound, and its first two derivatives.

    ``-log d`` for ``d >= delta``; below, the quadratic that matches its value,
    slope and curvature at ``delta``: ``((d - 2 delta) / delta)^2 / 2 - 1/2 - log delta``.
    It is finite everywhere, so infeasible iterates are allowed.

    Args:
        d: distances to the bound [rad], any shape (negative when violated).
        delta: threshold of the quadratic extension [rad], positive.

    Returns:
        Value, first and second derivative w.r.t. ``d``, each of ``d``'s shape.
    """
    d = np.asarray(d, dtype=float)
    inside = d >= delta
    safe = np.where(inside, d, 1.0)
    r = (d - 2.0 * delta) / delta
    value = np.where(inside, -np.log(safe), 0.5 * r * r - 0.5 - np.log(delta))
    grad = np.where(inside, -1.0 / safe, r / delta)
    hess = np.where(inside, 1.0 / (safe * safe), 1.0 / (delta * delta))
    return value, grad, hess


def bound_distances(problem: Problem, xs: np.ndarray) -> np.ndarray:
    """Distances of the joint angles to their bounds, (N+1, 8): lower bounds first, then upper [rad]."""
    q = xs[:, _JOINTS]
    lim = problem.limits
    return np.hstack([q - lim.joint_lower, lim.joint_upper - q])


def barrier_weights(problem: Problem, n_nodes: int) -> np.ndarray:
    """Weights of the barrier at the nodes, (n_nodes, 1): dt [s], and 1 at the terminal node."""
    weights = np.full((n_nodes, 1), problem.dt)
    weights[-1] = 1.0
    return weights


def joint_barrier(problem: Problem, xs: np.ndarray, mu: float, delta: float) -> tuple[float, np.ndarray, np.ndarray]:
    """The barrier term of the joint limits along a trajectory, with its derivatives.

    ``mu * sum_k w_k sum_j [B(q_kj - lower_j) + B(upper_j - q_kj)]`` over the nodes
    k = 0..N, with B the relaxed log barrier and the weights of the cost: ``w_k = dt``,
    except ``w_N = 1`` at the terminal node.

    Args:
        problem: its dt and joint limits are used.
        xs: states (N+1, 10) [rad, rad/s].
        mu: barrier weight [cost / s].
        delta: threshold of the quadratic extension [rad].

    Returns:
        The value, its gradient (N+1, 4) and its diagonal Hessian (N+1, 4) w.r.t. the
        joint angles of each node.
    """
    d = bound_distances(problem, xs)
    b, g, h = relaxed_log_barrier(d, delta)
    scale = mu * barrier_weights(problem, len(xs))
    return float(np.sum(scale * b)), scale * (g[:, :4] - g[:, 4:]), scale * (h[:, :4] + h[:, 4:])


def task_cost(problem: Problem, xs: np.ndarray, us: np.ndarray) -> float:
    """The problem's cost (barrier excluded) of a trajectory.

    Args:
        problem: the problem (weights, x_des, dt).
        xs: states (N+1, 10) [rad, rad/s].
        us: pair torques (N, 4) [N m].

    Returns:
        ``dt * sum(|x_k - x_des|^2_Q + |u_k|^2_R) + |x_N - x_des|^2_Qf``.
    """
    w = problem.weights
    dx = xs - problem.x_des
    running = np.sum(dx[:-1] ** 2 @ w.Q) + np.sum(us**2 @ w.R)
    return float(problem.dt * running + dx[-1] ** 2 @ w.Qf)


def cold_start(problem: Problem) -> tuple[np.ndarray, np.ndarray]:
    """The from-scratch guess: zero torques, and the states they give, x0 throughout.

    In free fall, gravity does not act on the shape and the attitude, so the
    robot dropped at rest stays at x0 without torques: the guess is feasible.

    Args:
        problem: the problem.

    Returns:
        States (N+1, 10) [rad, rad/s] and pair torques (N, 4) [N m].
    """
    return np.tile(problem.x0, (problem.N + 1, 1)), np.zeros((problem.N, problem.nu))


def box_qp(
    H: np.ndarray, g: np.ndarray, lower: np.ndarray, upper: np.ndarray, x: np.ndarray, max_iter: int = 30
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Minimise ``x' H x / 2 + g' x`` subject to ``lower <= x <= upper`` by projected Newton.

    Tassa, Mansard and Todorov (2014), Algorithm 3: Newton steps on the free
    variables (those not at a bound with the gradient pushing outwards), with an
    Armijo search along the projected arc.

    Args:
        H: symmetric positive definite Hessian (n, n).
        g: gradient (n,).
        lower, upper: bounds (n,), ``lower <= upper``.
        x: starting point (n,), projected onto the box.
        max_iter: Newton iteration cap.

    Returns:
        The minimiser, the mask of its free variables and the upper Cholesky factor
        of ``H`` restricted to them, or None in its place when that block is not
        positive definite.
    """
    x = np.minimum(np.maximum(x, lower), upper)
    value = 0.5 * x @ H @ x + g @ x
    tolerance = 1e-20 * max(1.0, g @ g)
    for iteration in range(max_iter + 1):
        grad = g + H @ x
        free = ~(((x <= lower) & (grad > 0)) | ((x >= upper) & (grad < 0)))
        if not free.any():
            return x, free, np.empty((0, 0))
        index = np.flatnonzero(free)
        factor, info = lapack.dpotrf(H[index[:, None], index])
        if info != 0:
            return x, free, None
        grad_free = grad[index]
        if grad_free @ grad_free <= tolerance or iteration == max_iter:
            return x, free, factor
        step = np.zeros_like(x)
        step[index] = -lapack.dpotrs(factor, grad_free)[0]
        alpha = 1.0
        while True:
            candidate = np.minimum(np.maximum(x + alpha * step, lower), upper)
            candidate_value = 0.5 * candidate @ H @ candidate + g @ candidate
            if candidate_value - value <= 0.1 * grad @ (candidate - x) or alpha < 1e-10:
                break
            alpha *= 0.5
        decrease = value - candidate_value
        x, value = candidate, candidate_value
        if decrease <= 1e-14 * (1.0 + abs(value)):
            tolerance = np.inf  # no progress left: return at the next gradient evaluation
    raise AssertionError("unreachable")  # pragma: no cover


class _Buffered:
    """A CasADi Function evaluated in place on numpy arrays through ``Function.buffer``.

    A few microseconds of overhead per call, against tens for a regular call.
    Inputs and outputs are C-ordered views of CasADi's column-major storage.
    """

    def __init__(self, function: ca.Function, inputs: list[tuple[int, ...]], outputs: list[tuple[int, ...]]) -> None:
        self._buffer, self._eval = function.buffer()
        self.inputs = [np.zeros(shape) for shape in inputs]
        self.outputs = [np.zeros(shape) for shape in outputs]
        for i, array in enumerate(self.inputs):
            assert array.size == function.nnz_in(i)
            self._buffer.set_arg(i, memoryview(array))
        for i, array in enumerate(self.outputs):
            assert array.size == function.nnz_out(i)
            self._buffer.set_res(i, memoryview(array))

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        for array, value in zip(self.inputs, args, strict=True):
            array[...] = value
        self._eval()
        return self.outputs


@dataclass
class _Iterate:
    """A trajectory and its linearisation."""

    xs: np.ndarray  # (N+1, nx)
    us: np.ndarray  # (N, nu)
    gaps: np.ndarray  # (N, nx): F(x_k, u_k) - x_{k+1}
    jac_t: np.ndarray  # (N, nz, nx): dF/dz transposed
    task: float  # cost without barrier
    hess: np.ndarray | None = None  # (N, nz, nz): Hessian of lam' F, exact mode only


@dataclass
class _Policy:
    """The backward pass's result: gains, value function and the LQ model's cost terms."""

    k: np.ndarray  # (N, nu)
    K: np.ndarray  # (N, nu, nx)
    Vx: np.ndarray  # (N+1, nx)
    Vxx: np.ndarray  # (N+1, nx, nx)
    lz: np.ndarray  # (N, nz) cost gradients
    Hzz: np.ndarray  # (N, nz, nz) model Hessians (cost, barrier and, if exact, dynamics)
    lx_final: np.ndarray
    Hxx_final: np.ndarray


class _DDPSolver:
    """Evaluations and passes of one DDP solve."""

    def __init__(self, problem: Problem, functions: OcpFunctions, options: DDPOptions) -> None:
        self.problem, self.functions, self.options = problem, functions, options
        N = problem.N
        self.nx, self.nu = nx, nu = problem.nx, problem.nu
        self.nz = nz = nx + nu

        def mapped(function: ca.Function) -> ca.Function:
            return function.map(N, "thread", options.threads) if options.threads > 1 else function.map(N)

        self._jac = _Buffered(mapped(functions.step_jac), [(N, nx), (N, nu)], [(N, nx), (N, nz, nx)])
        self._hess = (_Buffered(mapped(functions.step_hess), [(N, nx), (N, nu), (N, nx)], [(N, nz * (nz + 1) // 2)])
                      if options.hessian == "exact" else None)
        self._step = _Buffered(functions.step, [(nx,), (nu,)], [(nx,)])
        rows, cols = np.triu_indices(nz)
        order = np.lexsort((rows, cols))  # column-major upper triangle, as step_hess returns it
        self._triu = (rows[order], cols[order])
        self.torque = problem.limits.torque
        self.timers = {"derivatives": 0.0, "backward": 0.0, "forward": 0.0, "model": 0.0}
        self.counts = {"backward_passes": 0, "rollouts": 0, "box_qps": 0, "mu_updates": 0, "gauss_newton_fallbacks": 0}

    def linearise(self, xs: np.ndarray, us: np.ndarray, lam: np.ndarray | None = None) -> _Iterate:
        """Gaps and dynamics Jacobians of all stages in one mapped call; Hessians of ``lam' F`` if given."""
        start = time.perf_counter()
        x_next, jac_t = self._jac(xs[:-1], us)
        it = _Iterate(xs=xs, us=us, gaps=x_next - xs[1:], jac_t=jac_t.copy(), task=task_cost(self.problem, xs, us))
        if self._hess is not None and lam is not None:
            (upper,) = self._hess(xs[:-1], us, lam)
            hess = np.empty((self.problem.N, self.nz, self.nz))
            rows, cols = self._triu
            hess[:, rows, cols] = upper
            hess[:, cols, rows] = upper
            it.hess = hess
        self.timers["derivatives"] += time.perf_counter() - start
        return it

    def merit(self, xs: np.ndarray, task: float, mu: float) -> float:
        """Cost plus barrier."""
        return task + joint_barrier(self.problem, xs, mu, self.options.barrier_delta * mu)[0]

    def backward(self, it: _Iterate, mu: float, reg: float, k_prev: np.ndarray, curvature: bool) -> _Policy | None:
        """Riccati recursion with box-QP feedforwards; None when a ``Q_uu`` is not positive definite.

        The dynamics' curvature ``it.hess`` enters when ``curvature`` is set.
        """
        start = time.perf_counter()
        self.counts["backward_passes"] += 1
        problem, fns = self.problem, self.functions
        N, nx, nu, nz = problem.N, self.nx, self.nu, self.nz
        _, bar_grad, bar_hess = joint_barrier(problem, it.xs, mu, self.options.barrier_delta * mu)
        joints = np.arange(2, 6)
        lz = fns.running_grad(it.xs[:-1], it.us)
        lz[:, joints] += bar_grad[:-1]
        # [Hzz | lz] per stage: the cost's quadratic model, with the dynamics' curvature if exact.
        H_aug = np.zeros((N, nz, nz + 1))
        H_aug[:, :, :nz] = fns.running_hess + it.hess if curvature and it.hess is not None else fns.running_hess
        H_aug[:, joints, joints] += bar_hess[:-1]
        H_aug[:, :, nz] = lz
        lx_final = fns.terminal_grad(it.xs[-1])
        lx_final[joints] += bar_grad[-1]
        Hxx_final = fns.terminal_hess.copy()
        Hxx_final[joints, joints] += bar_hess[-1]

        Vx = np.empty((N + 1, nx))
        Vxx = np.empty((N + 1, nx, nx))
        Vx[N], Vxx[N] = lx_final, Hxx_final
        k = np.empty((N, nu))
        K = np.empty((N, nu, nx))
        reg_eye = reg * np.eye(nu)
        lower_all, upper_all = -self.torque - it.us, self.torque - it.us
        W = np.empty((nx, nz + 1))  # [V_xx' F_z' | V_x' + V_xx' f]
        jac_t, gaps = it.jac_t, it.gaps
        for t in range(N - 1, -1, -1):
            vxx = Vxx[t + 1]
            F_t = jac_t[t]
            np.matmul(vxx, F_t.T, out=W[:, :nz])
            np.matmul(vxx, gaps[t], out=W[:, nz])
            W[:, nz] += Vx[t + 1]
            Q = H_aug[t] + F_t @ W  # [Qzz | Qz]
            Quu = Q[nx:, nx:nz] + reg_eye
            factor, info = lapack.dpotrf(Quu)
            if info != 0:
                self.timers["backward"] += time.perf_counter() - start
                return None
            X = lapack.dpotrs(factor, Q[nx:])[0]
            kt, Kt = -X[:, nz], -X[:, :nx]
            lower, upper = lower_all[t], upper_all[t]
            if ((kt < lower) | (kt > upper)).any():
                self.counts["box_qps"] += 1
                kt, free, factor = box_qp(Quu, Q[nx:, nz], lower, upper, k_prev[t], self.options.box_qp_iter)
                if factor is None:
                    self.timers["backward"] += time.perf_counter() - start
                    return None
                Kt = np.zeros((nu, nx))
                if free.any():
                    Kt[free] = -lapack.dpotrs(factor, Q[nx:][free, :nx])[0]
            k[t], K[t] = kt, Kt
            Qux_t = Q[nx:, :nx].T
            Vx[t] = Q[:nx, nz] + Qux_t @ kt
            v = Q[:nx, :nx] + Qux_t @ Kt
            np.add(v, v.T, out=Vxx[t])
            Vxx[t] *= 0.5
        self.timers["backward"] += time.perf_counter() - start
        return _Policy(k=k, K=K, Vx=Vx, Vxx=Vxx, lz=lz, Hzz=H_aug[:, :, :nz], lx_final=lx_final,
                       Hxx_final=Hxx_final)

    def model(self, it: _Iterate, policy: _Policy) -> tuple[float, float]:
        """The LQ model's change of cost along the step of length alpha: ``alpha g1 + alpha^2 g2 / 2``.

        The step's linear rollout ``s_{k+1} = A s_k + B (k_k + K_k s_k) + f_k``, ``s_0 = 0``,
        scales with alpha when the gaps are closed by alpha, as the forward pass does.

        Returns:
            ``(g1, g2)``.
        """
        start = time.perf_counter()
        N, nx = self.problem.N, self.nx
        dz = np.empty((N + 1, self.nz))
        dz[0, :nx] = 0.0
        k, K, jac_t, gaps = policy.k, policy.K, it.jac_t, it.gaps
        for t in range(N):
            s = dz[t, :nx]
            dz[t, nx:] = k[t] + K[t] @ s
            dz[t + 1, :nx] = dz[t] @ jac_t[t] + gaps[t]
        s_final, stages = dz[N, :nx], dz[:N]
        g1 = float(np.sum(policy.lz * stages) + policy.lx_final @ s_final)
        g2 = float(np.einsum("ti,tij,tj->", stages, policy.Hzz, stages) + s_final @ policy.Hxx_final @ s_final)
        self.timers["model"] += time.perf_counter() - start
        return g1, g2

    def rollout(self, it: _Iterate, policy: _Policy, alpha: float) -> tuple[np.ndarray, np.ndarray]:
        """Nonlinear rollout of the policy, the gaps closed by ``alpha``."""
        start = time.perf_counter()
        self.counts["rollouts"] += 1
        xs = np.empty_like(it.xs)
        us = it.us + alpha * policy.k
        xs[0] = it.xs[0]
        keep = (1.0 - alpha) * it.gaps
        lo, hi = -self.torque, self.torque
        K, step = policy.K, self._step
        (x_next,) = step.outputs
        with np.errstate(over="ignore", invalid="ignore"):
            for t in range(self.problem.N):
                u = us[t]
                u += K[t] @ (xs[t] - it.xs[t])
                np.minimum(np.maximum(u, lo, out=u), hi, out=u)
                step(xs[t], u)
                np.subtract(x_next, keep[t], out=xs[t + 1])
        self.timers["forward"] += time.perf_counter() - start
        return xs, us

    def costate(self, policy: _Policy, predicted: np.ndarray) -> np.ndarray:
        """The LQ model's costates at a new trajectory, (N, nx).

        The gradient of each next value function at the step's prediction of the
        next state, given as its change from the old one (N, nx).
        """
        return policy.Vx[1:] + np.einsum("tij,tj->ti", policy.Vxx[1:], predicted)


def _next_mu(mu: float, options: DDPOptions) -> float:
    return max(options.mu_final, min(options.mu_factor * mu, mu**1.5))


def solve_ddp(
    problem: Problem,
    options: DDPOptions = DDPOptions(),
    guess: tuple[np.ndarray, np.ndarray] | None = None,
    functions: OcpFunctions | None = None,
    compiled: bool = True,
) -> Solution:
    """Solve a falling-cat problem by multiple-shooting DDP (iLQR by default).

    Args:
        problem: the problem (its x0 is the drop).
        options: iteration, barrier, regularisation and line-search settings.
        guess: states (N+1, 10) [rad, rad/s] and pair torques (N, 4) [N m] to start
            from (a previous solution, a neighbour's); ``cold_start`` when None. The
            first state is replaced by x0 and torques are clipped to their box.
        functions: the stage functions; built (and compiled, if asked) when None.
        compiled: compile the stage functions to C when they are built here.

    Returns:
        The ``Solution``: ``cost`` is the task cost without the barrier; ``converged``
        is True only when the expected decrease and the gaps met the tolerances at
        the final barrier weight. ``stats`` holds the time breakdown [s] and counters.

    Raises:
        SolverError: the guess has the wrong shape.
    """
    if functions is None:
        functions = build_ocp_functions(problem, compiled=compiled)
    N, nx, nu = problem.N, problem.nx, problem.nu
    if guess is None:
        xs, us = cold_start(problem)
        mu = options.mu_init
    else:
        xs, us = (np.array(a, dtype=float) for a in guess)
        if xs.shape != (N + 1, nx) or us.shape != (N, nu):
            raise SolverError(f"warm start must be xs ({N + 1}, {nx}) and us ({N}, {nu}), "
                              f"got {xs.shape} and {us.shape}")
        mu = options.mu_warm
    xs[0] = problem.x0
    us = np.clip(us, -problem.limits.torque, problem.limits.torque)

    start = time.perf_counter()
    solver = _DDPSolver(problem, functions, options)
    it = solver.linearise(xs, us)
    merit = solver.merit(it.xs, it.task, mu)
    reg = reg_start = options.reg_init  # reg_start: the regularisation at the start of this iteration
    curvature = options.hessian == "exact"  # this iteration uses the dynamics' curvature
    k_prev = np.zeros((N, nu))
    duality = 2 * nu * (problem.horizon + 1.0)  # weighted count of bounds
    status, converged, iterations = "max_iter", False, 0
    decrement, max_gap, alpha = float("nan"), float("nan"), 0.0
    while True:
        if not np.isfinite(merit):
            status = "non_finite"
            break
        policy = solver.backward(it, mu, reg, k_prev, curvature)
        if policy is None:
            reg = reg * options.reg_factor
            if curvature and reg > options.exact_reg_max:
                curvature, reg = False, reg_start
                solver.counts["gauss_newton_fallbacks"] += 1
            elif reg > options.reg_max:
                status = "regularisation_limit"
                break
            continue
        g1, g2 = solver.model(it, policy)
        decrement = -(g1 + 0.5 * g2)
        max_gap = float(np.abs(it.gaps).max(initial=0.0))
        feasible = max_gap <= options.defect_tol
        stationary = feasible and abs(decrement) <= options.tol * (1.0 + abs(merit))
        if feasible and abs(decrement) <= max(options.tol * (1.0 + abs(merit)), options.mu_kappa * mu * duality):
            if mu > options.mu_final:
                mu = _next_mu(mu, options)
                solver.counts["mu_updates"] += 1
                merit = solver.merit(it.xs, it.task, mu)
                continue
            if stationary:
                status, converged = "converged", True
                break
        if iterations >= options.max_iter:
            break
        iterations += 1
        alpha, accepted = 1.0, False
        while alpha >= options.alpha_min:
            predicted = alpha * g1 + 0.5 * alpha * alpha * g2
            xs_try, us_try = solver.rollout(it, policy, alpha)
            merit_try = solver.merit(xs_try, task_cost(problem, xs_try, us_try), mu)
            change = merit_try - merit
            accepted = bool(np.isfinite(merit_try)) and (
                (predicted < 0 and change <= options.armijo * predicted)
                or (predicted >= 0 and not feasible and change <= options.accept_increase * predicted))
            if accepted:
                break
            alpha *= 0.5
        if options.verbose:
            print(f"ddp {iterations:4d}  merit {merit:.8e}  decrement {decrement:.2e}  gap {max_gap:.1e}  "
                  f"mu {mu:.1e}  reg {reg:.0e}  alpha {alpha if accepted else 0.0:.3g}")
        if accepted:
            k_prev = policy.k
            lam = None
            if options.hessian == "exact":
                lam = solver.costate(policy, xs_try[1:] + (1.0 - alpha) * it.gaps - it.xs[1:])
            it = solver.linearise(xs_try, us_try, lam)
            merit = merit_try
            reg = reg_start = max(options.reg_min, reg / options.reg_factor)
            curvature = options.hessian == "exact"
        else:
            reg = reg * options.reg_factor
            if curvature and reg > options.exact_reg_max:
                curvature, reg = False, reg_start
                solver.counts["gauss_newton_fallbacks"] += 1
            elif reg > options.reg_max:
                status = "line_search_failed"
                break
    solve_time = time.perf_counter() - start

    stats = {
        "hessian": options.hessian,
        "mu": mu,
        "regularisation": reg,
        "expected_decrease": float(decrement),
        "max_gap": float(max_gap),
        "merit": float(merit),
        "barrier": float(merit - it.task),
        "last_alpha": float(alpha),
        **{f"time_{name}_s": float(value) for name, value in solver.timers.items()},
        **{name: int(value) for name, value in solver.counts.items()},
    }
    return evaluate(
        problem, it.xs, it.us, functions.step,
        cost=it.task, status=status, converged=converged, iterations=iterations,
        solve_time=solve_time, solver="ddp", stats=stats,
    )
