"""Multiple-shooting DDP of the falling-cat problem: iLQR or exact DDP, box torques, relaxed barriers.

The alternative to the Ipopt transcription (``shooting``), in the spirit of the
paper's solver (Li et al.'s multiple-shooting DDP with a relaxed barrier):

- States and torques are both iterates. The gaps ``f_k = F(x_k, u_k) - x_{k+1}``
  enter the backward pass (the next value's gradient is taken at the predicted
  state, ``V_x' + V_xx' f_k``) and the forward pass closes them by a factor
  ``1 - alpha`` (Crocoddyl's FDDP rule): ``x_{k+1} = F(x_k, u_k) - (1 - alpha) f_k``,
  so a full step leaves a dynamically feasible trajectory.
- Joint limits: a relaxed log barrier on each bound, ``-mu log d`` for
  ``d >= delta``, its C2 quadratic extension below ``delta`` (Hauser and Saccon;
  Feller and Ebenbauer), weighted like the cost (dt at every node, 1 at the last).
  ``mu`` decreases from ``mu_init`` to ``mu_final`` (Fiacco-McCormick: when the
  expected decrease falls below ``mu_kappa`` times the barrier's duality measure);
  ``delta = barrier_delta * mu`` shrinks with it, so that the final iterate crosses
  a bound by at most a negligible amount.
- Torque limits: Box-DDP (Tassa, Mansard and Todorov 2014): each stage's feedforward
  solves the box QP of its ``Q_uu`` by projected Newton; the feedback rows of
  clamped torques are zero; the forward pass clips torques to the box.
- Second order of the dynamics: Gauss-Newton (iLQR) by default. ``hessian="exact"``
  adds the curvature of ``lambda' F`` at every stage, with ``lambda`` the LQ model's
  costate ``V_x' + V_xx' dx'`` at the new trajectory, i.e. DDP's ``V_x'`` carried from
  the previous backward pass so that all stages are evaluated in one mapped call;
  an iteration whose curvature makes a ``Q_uu`` indefinite, or leaves no acceptable
  step, falls back to Gauss-Newton.
- Levenberg-Marquardt regularisation of ``Q_uu`` (up on failure, down on success);
  backtracking line search on cost plus barrier, with Armijo's test against the LQ
  model's prediction (Crocoddyl's test for steps that close gaps).
- Stops when the gaps are below ``defect_tol``, the barrier weight is at its final
  value and the model's expected decrease of a full step is below ``tol``.

Where the time goes: the dynamics Jacobians (and curvatures) of all stages come
from one mapped CasADi call per iteration; the Riccati sweep, the nonlinear
rollout and the LQ model's rollout are each one ``mapaccum`` of an SX stage
Function, compiled to C as a whole (``compiled=True``; ``codegen.compiled_mapaccums``),
so neither Python nor CasADi's virtual machine runs per stage. ``stats`` reports the split.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np

from cheetah_ocp.checks import (
    MAX_THREADS,
    check_choice,
    check_count,
    check_flags,
    check_nonnegative,
    check_positive,
    check_tolerance,
    check_type,
)
from cheetah_ocp.codegen import compiled_mapaccums
from cheetah_ocp.exceptions import SolverError
from cheetah_ocp.guesses import REPAIR_MARGIN, check_clear_start, check_repair_depth, checked_guess, repaired
from cheetah_ocp.ocp_functions import (
    OcpFunctions,
    block_entries,
    check_functions,
    horizon_map,
    ocp_functions,
    upper_triangle,
)
from cheetah_ocp.problem import JOINT_ANGLES, Problem
from cheetah_ocp.riccati import Buffered, backward_sweep, buffered_sweeps, model_stage, riccati_stage
from cheetah_ocp.trajectory import Solution, evaluate

DDPHessian = Literal["gauss_newton", "exact"]

#: A guess's nodes with self-collision margins below zero (but not deep) are moved toward x0
#: until their margins are at least this [m]: the log barrier needs them positive.
SHALLOW_REPAIR_MARGIN = 1e-5


@dataclass(frozen=True)
class DDPOptions:
    """Options of the DDP solve.

    Attributes:
        max_iter: iteration cap (one backward pass and one line search each).
        tol: stopping tolerance on the model's expected decrease of a full step,
            relative to ``1 + |merit|`` (the cost with the barriers).
        defect_tol: largest gap ``|F(x_k, u_k) - x_{k+1}|`` at convergence [rad, rad/s].
        mu_init: initial barrier weight, from scratch [cost / s].
        mu_warm: initial barrier weight when a guess is given [cost / s].
        mu_final: final barrier weight; convergence is declared only there [cost / s].
        mu_factor: linear factor of the barrier decrease; the update is
            ``mu <- max(mu_final, min(mu_factor mu, mu^1.5))``.
        mu_kappa: the barrier weight is decreased once the expected decrease is
            below ``mu_kappa`` times the barrier's duality measure, ``mu`` times the
            weighted number of bounds ``(2 b + nc) (T + 1)``, b the state's bounded entries
            (the 4 joint angles, and with speed bounds the 4 joint rates too). None: 10 for the relaxed
            joint barrier alone, 0.1 with the self-collision log barrier (measured:
            with 10 the DDP stopped 1.1 % above Ipopt's optimum on a drop where the
            constraint is active, with 0.1 it reached it).
        barrier_delta: the barrier is quadratic below ``delta = barrier_delta * mu``
            [rad per (cost / s)].
        bound_push: a guess's joint angles are moved at least this far inside their
            bounds [rad] (as Ipopt's bound push): the barrier's curvature at a
            bound would otherwise take many iterations to leave it.
        hessian: ``"gauss_newton"`` (iLQR) or ``"exact"`` (DDP, with the dynamics'
            second-order term; an iteration where it fails falls back to Gauss-Newton).
        reg_init: initial Levenberg-Marquardt regularisation of ``Q_uu``
            [cost / (N m)^2]; large (``Q_uu`` is about ``2 dt R``) so that the first
            steps are damped: on the measured drops it led to the better local optima.
        reg_min, reg_max: its bounds; the solve stops when it exceeds ``reg_max``.
        reg_factor: its increase on a non-positive ``Q_uu`` or a failed line
            search, and its decrease on an accepted step.
        alpha_min: smallest line-search step; steps are halved from 1.
        armijo: a step is accepted when the actual decrease is at least this
            fraction of the predicted one.
        accept_increase: while gaps remain, a step predicted to increase the
            cost is accepted when the increase is below this multiple of the
            prediction.
        box_qp_iter: projected-Newton iterations of each stage's box QP (a fixed
            number: the backward pass is one compiled sweep).
        threads: threads over which the stage Jacobians are evaluated.
        verbose: print one line per iteration.
        repair_depth: a guess's nodes whose self-collision margins are below
            ``-repair_depth`` [m] are moved toward x0 until their margins are at least
            ``guesses.REPAIR_MARGIN``, as the other solvers do (``guesses.repaired``);
            the others whose margins are below zero (the optimum of another solver may
            have active margins a little below zero) only until they are
            ``SHALLOW_REPAIR_MARGIN`` [m]: DDP keeps every iterate collision-free (its
            margins are a log barrier).
            With None, a colliding guess is refused.
    """

    max_iter: int = 500
    tol: float = 1e-8
    defect_tol: float = 1e-8
    mu_init: float = 1e-1
    mu_warm: float = 1e-4
    mu_final: float = 1e-8
    mu_factor: float = 0.2
    mu_kappa: float | None = None
    barrier_delta: float = 1e-2
    bound_push: float = 1e-5
    hessian: DDPHessian = "gauss_newton"
    reg_init: float = 1e-2
    reg_min: float = 1e-9
    reg_max: float = 1e6
    reg_factor: float = 10.0
    alpha_min: float = 1e-3
    armijo: float = 1e-4
    accept_increase: float = 2.0
    box_qp_iter: int = 6
    threads: int = 1
    verbose: bool = False
    repair_depth: float | None = 0.02

    def __post_init__(self) -> None:
        check_repair_depth(self.repair_depth)
        check_choice("hessian", self.hessian, DDPHessian)
        check_tolerance(tol=self.tol, defect_tol=self.defect_tol)
        check_positive(mu_init=self.mu_init, mu_warm=self.mu_warm, mu_final=self.mu_final, mu_factor=self.mu_factor,
                       barrier_delta=self.barrier_delta, bound_push=self.bound_push, reg_init=self.reg_init,
                       reg_min=self.reg_min, reg_max=self.reg_max, alpha_min=self.alpha_min)
        if self.mu_kappa is not None:
            check_positive(mu_kappa=self.mu_kappa)
        if not (self.mu_final <= self.mu_init and self.mu_final <= self.mu_warm):
            raise SolverError("barrier weights must satisfy 0 < mu_final <= mu_init, mu_warm")
        if not 0 < self.mu_factor < 1:
            raise SolverError(f"mu_factor must be in (0, 1), got {self.mu_factor}")
        check_positive(reg_factor=self.reg_factor)
        check_nonnegative(armijo=self.armijo, accept_increase=self.accept_increase)
        check_flags(verbose=self.verbose)
        if not (self.reg_min <= self.reg_max and self.reg_factor > 1 and self.alpha_min <= 1
                and 0 <= self.armijo < 1 and 0 <= self.accept_increase < np.inf):
            # each failed backward pass multiplies the regularisation until it passes reg_max; the
            # line search halves its step until it is below alpha_min
            raise SolverError("regularisation and line search must satisfy reg_min <= reg_max, reg_factor > 1, "
                              "alpha_min <= 1, 0 <= armijo < 1 and a finite accept_increase >= 0")
        check_count("max_iter", self.max_iter)
        check_count("threads", self.threads, 1, maximum=MAX_THREADS)
        check_count("box_qp_iter", self.box_qp_iter)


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


def joint_barrier(problem: Problem, xs: np.ndarray, mu: float, delta: float) -> tuple[float, np.ndarray, np.ndarray]:
    """The barrier term of the joint limits (and speed limits) along a trajectory, with its derivatives.

    ``mu * sum_k w_k sum_j [B(z_kj - lower_j) + B(upper_j - z_kj)]`` over the nodes
    k = 0..N, z the state's bounded block (``Problem.state_bounds``: the joint angles, and
    the joint rates with speed bounds), B the relaxed log barrier and the weights of the
    cost: ``w_k = dt``, except ``w_N = 1`` at the terminal node.

    Args:
        problem: its dt and state bounds are used.
        xs: states (N+1, 10) [rad, rad/s].
        mu: barrier weight [cost / s].
        delta: threshold of the quadratic extension [rad, rad/s].

    Returns:
        The value, its gradient (N+1, m) and its diagonal Hessian (N+1, m) w.r.t. the
        block of each node (m = 4, or 8 with speed bounds).
    """
    block, lower, upper = problem.state_bounds()
    z = xs[:, block]
    b_lo, g_lo, h_lo = relaxed_log_barrier(z - lower, delta)
    b_hi, g_hi, h_hi = relaxed_log_barrier(upper - z, delta)
    scale = np.full((len(xs), 1), mu * problem.dt)
    scale[-1] = mu
    return float(np.sum(scale * (b_lo + b_hi))), scale * (g_lo - g_hi), scale * (h_lo + h_hi)


def rollout_stage(problem: Problem, functions: OcpFunctions) -> ca.Function:
    """One stage of the forward pass, as an SX Function to map forwards over the horizon.

    ``u = clip(u_ref + k + K (x - x_ref))`` to the torque box, then
    ``x_next = F(x, u) - keep``: inputs ``(x, x_ref, u_ref, k, K, keep)``, outputs
    ``(x_next, u)``. The forward pass passes ``alpha k`` and ``keep = (1 - alpha) f``.
    """
    nx, nu = problem.nx, problem.nu
    x, x_ref, keep = ca.SX.sym("x", nx), ca.SX.sym("x_ref", nx), ca.SX.sym("keep", nx)
    u_ref, k, K = ca.SX.sym("u_ref", nu), ca.SX.sym("k", nu), ca.SX.sym("K", nu, nx)
    torque = ca.DM(problem.limits.torque)
    u = ca.fmin(ca.fmax(u_ref + k + K @ (x - x_ref), -torque), torque)
    x_next = functions.dynamics.step(x, u, problem.dt) - keep
    return ca.Function("ddp_rollout", [x, x_ref, u_ref, k, K, keep], [x_next, u],
                       ["x", "x_ref", "u_ref", "k", "K", "keep"], ["x_next", "u"])


@dataclass
class _Iterate:
    """A trajectory and its linearisation."""

    xs: np.ndarray  # (N+1, nx)
    us: np.ndarray  # (N, nu)
    gaps: np.ndarray  # (N, nx): F(x_k, u_k) - x_{k+1}
    jac_t: np.ndarray  # (N, nz, nx): dF/dz transposed
    task: float  # cost without barrier
    hess: np.ndarray | None = None  # (N, nz (nz + 1) / 2): curvature of lam' F, exact mode only


@dataclass
class _Policy:
    """The backward pass's result: gains, value function and the LQ model's cost terms."""

    k: np.ndarray  # (N, nu)
    K_t: np.ndarray  # (N, nx, nu): feedback gains transposed
    Vx: np.ndarray  # (N+1, nx)
    Vxx: np.ndarray  # (N+1, nx, nx)
    lz: np.ndarray  # (N, nz) cost gradients
    h_diag: np.ndarray  # (N, nz) diagonal of the cost and barrier Hessian
    hess: np.ndarray | None  # (N, nz (nz + 1) / 2) dynamics' curvature used, or None
    lx_final: np.ndarray
    Hxx_final: np.ndarray
    box_residual: float  # largest free gradient left by the box QPs


_SWEEPS: dict[tuple, list[ca.Function]] = {}


def _sweeps(problem: Problem, functions: OcpFunctions, box_iter: int, compiled: bool) -> list[ca.Function]:
    """The Riccati sweep, the rollout and the model's rollout over the horizon, built (and compiled) once."""
    key = (problem.structure_fingerprint(), box_iter, compiled)
    if key not in _SWEEPS:
        def stages() -> list[ca.Function]:
            return [riccati_stage(problem.nx, problem.nu, box_iter), rollout_stage(problem, functions),
                    model_stage(problem.nx, problem.nu)]

        _SWEEPS[key] = compiled_mapaccums(stages, problem.N, "cheetah_ocp_ddp" if compiled else None,
                                          {"problem": problem.structure_fingerprint(), "box_iter": box_iter})
    return _SWEEPS[key]


class _DDPSolver:
    """Evaluations and passes of one DDP solve: mapped CasADi Functions, numpy glue."""

    def __init__(self, problem: Problem, functions: OcpFunctions, options: DDPOptions, compiled: bool) -> None:
        self.problem, self.functions, self.options = problem, functions, options
        N = problem.N
        self.nx, self.nu = nx, nu = problem.nx, problem.nu
        nz = nx + nu
        n_upper = nz * (nz + 1) // 2

        self._jac = Buffered(horizon_map(functions.step_jac, N, options.threads), [(N, nx), (N, nu)],
                             [(N, nx), (N, nz, nx)])
        self._hess = (Buffered(horizon_map(functions.step_hess, N, options.threads), [(N, nx), (N, nu), (N, nx)],
                               [(N, n_upper)]) if options.hessian == "exact" else None)
        riccati, rollout, model = _sweeps(problem, functions, options.box_qp_iter, compiled)
        self._riccati, self._model = buffered_sweeps(riccati, model, nx, nu, N)
        self._rollout = Buffered(rollout, [(nx,), (N, nx), (N, nu), (N, nu), (N, nx, nu), (N, nx)],
                                 [(N, nx), (N, nu)])
        self._zero_curvature = np.zeros((N, n_upper))
        self._block = problem.state_bounds()[0]  # the state entries of the joint (and speed) barrier
        self._bounded = np.arange(nx)[self._block]
        self._upper = upper_rows, upper_cols = upper_triangle(nz)  # as step_hess returns it
        self._joint_upper = block_entries(nz, JOINT_ANGLES)
        nc = functions.nc
        self._collision = (Buffered(functions.collision_jac.map(N + 1), [(N + 1, nu)], [(N + 1, nc), (N + 1, nu, nc)])
                           if nc else None)
        self._margins = Buffered(functions.collision.map(N + 1), [(N + 1, nu)], [(N + 1, nc)]) if nc else None
        self._node_weight = np.full(N + 1, problem.dt)
        self._node_weight[-1] = 1.0
        self._upper_weight = np.where(upper_rows == upper_cols, 1.0, 2.0)  # off-diagonal entries count twice
        self.torque = problem.limits.torque
        self.timers = {"derivatives": 0.0, "backward": 0.0, "forward": 0.0, "model": 0.0}
        self.counts = {"backward_passes": 0, "rollouts": 0, "mu_updates": 0, "gauss_newton_fallbacks": 0}

    def linearise(self, xs: np.ndarray, us: np.ndarray, lam: np.ndarray | None = None) -> _Iterate:
        """Gaps and dynamics Jacobians of all stages in one mapped call; the curvature of ``lam' F`` if given."""
        start = time.perf_counter()
        x_next, jac_t = self._jac(xs[:-1], us)
        it = _Iterate(xs=xs, us=us, gaps=x_next - xs[1:], jac_t=jac_t.copy(), task=self.functions.cost(xs, us))
        if self._hess is not None and lam is not None:
            it.hess = self._hess(xs[:-1], us, lam)[0].copy()
        self.timers["derivatives"] += time.perf_counter() - start
        return it

    def merit(self, xs: np.ndarray, task: float, mu: float) -> float:
        """Cost plus barriers (the self-collision barrier's value only: no derivatives evaluated)."""
        delta = self.options.barrier_delta * mu
        collision = 0.0
        if self._margins is not None:
            margin = self._margins(xs[:, JOINT_ANGLES])[0]
            if not np.all(margin > 0):
                return np.inf
            collision = float(np.sum(mu * self._node_weight[:, None] * -np.log(margin)))
        return task + joint_barrier(self.problem, xs, mu, delta)[0] + collision

    def collides(self, xs: np.ndarray) -> bool:
        """Whether a node of the trajectory has a self-collision margin <= 0 (outside the log barrier)."""
        return self._margins is not None and not np.all(self._margins(xs[:, JOINT_ANGLES])[0] > 0)

    def collision_barrier_derivatives(self, xs: np.ndarray, mu: float) -> tuple[np.ndarray, np.ndarray]:
        """Derivatives of the self-collision log barrier ``-mu w_k sum_c log m_c(q_k)`` (see ``merit``).

        Not relaxed, unlike the joint limits': a relaxed barrier let the iterates pass
        through the other leg, where the margins' bounds no longer guide them out
        (measured on the +-90 deg drops). The cold start is collision-free and the
        line search rejects steps that are not, so every iterate is collision-free.

        Returns:
            The gradient (N+1, 4) w.r.t. the joint angles of each node and the
            Gauss-Newton part of the Hessian (N+1, 4, 4), ``B'' grad m grad m'`` (the
            curvature of the margins is left out: measured, adding it made the DDP stop
            farther from Ipopt's optimum).
        """
        nodes = len(xs)
        if self._collision is None:
            return np.zeros((nodes, self.nu)), np.zeros((nodes, self.nu, self.nu))
        margin, jac_t = self._collision(xs[:, JOINT_ANGLES])
        scale = mu * self._node_weight[:, None]
        return ((jac_t @ (-scale / margin)[:, :, None])[:, :, 0],
                (jac_t * (scale / margin**2)[:, None, :]) @ jac_t.transpose(0, 2, 1))

    def backward(self, it: _Iterate, mu: float, reg: float, curvature: bool) -> _Policy | None:
        """The Riccati recursion with box-QP feedforwards, in one call; None when a ``Q_uu`` is not definite.

        The dynamics' curvature ``it.hess`` enters when ``curvature`` is set.
        """
        start = time.perf_counter()
        self.counts["backward_passes"] += 1
        problem, fns = self.problem, self.functions
        N = problem.N
        _, bar_grad, bar_hess = joint_barrier(problem, it.xs, mu, self.options.barrier_delta * mu)
        col_grad, col_hess = self.collision_barrier_derivatives(it.xs, mu)
        lz = fns.running_grad(it.xs[:-1], it.us)
        lz[:, self._block] += bar_grad[:-1]
        lz[:, JOINT_ANGLES] += col_grad[:-1]
        h_diag = np.tile(np.diag(fns.running_hess), (N, 1))
        h_diag[:, self._block] += bar_hess[:-1]
        lx_final = fns.terminal_grad(it.xs[-1])
        lx_final[self._block] += bar_grad[-1]
        lx_final[JOINT_ANGLES] += col_grad[-1]
        Hxx_final = fns.terminal_hess.copy()
        Hxx_final[self._bounded, self._bounded] += bar_hess[-1]
        Hxx_final[JOINT_ANGLES, JOINT_ANGLES] += col_hess[-1]
        hess = it.hess if curvature else None
        if self._collision is not None:  # the margins' curvature couples the joints: off the diagonal
            entries, rows, cols = self._joint_upper
            hess = (self._zero_curvature if hess is None else hess).copy()
            hess[:, entries] += col_hess[:-1, rows, cols]
        box = np.hstack([-self.torque - it.us, self.torque - it.us])
        lq = backward_sweep(self._riccati, lx_final, Hxx_final, it.jac_t, it.gaps, lz, h_diag,
                            self._zero_curvature if hess is None else hess, box, reg)
        self.timers["backward"] += time.perf_counter() - start
        if lq is None:
            return None
        return _Policy(k=lq.k, K_t=lq.K_t, Vx=lq.Vx, Vxx=lq.Vxx, lz=lz, h_diag=h_diag, hess=hess, lx_final=lx_final,
                       Hxx_final=Hxx_final, box_residual=lq.box_residual)

    def model(self, it: _Iterate, policy: _Policy) -> tuple[float, float]:
        """The LQ model's change of cost along the step of length alpha: ``alpha g1 + alpha^2 g2 / 2``.

        The step's linear rollout ``s_{k+1} = A s_k + B (k_k + K_k s_k) + f_k``, ``s_0 = 0``,
        scales with alpha when the gaps are closed by alpha, as the forward pass does.

        Returns:
            ``(g1, g2)``.
        """
        start = time.perf_counter()
        nx = self.nx
        s_next, du = self._model(np.zeros(nx), it.jac_t, policy.k, policy.K_t, it.gaps)
        dz = np.hstack([np.vstack([np.zeros((1, nx)), s_next[:-1]]), du])
        s_final = s_next[-1]
        g1 = float(np.sum(policy.lz * dz) + policy.lx_final @ s_final)
        g2 = float(np.sum(policy.h_diag * dz * dz) + s_final @ policy.Hxx_final @ s_final)
        if policy.hess is not None:
            rows, cols = self._upper
            g2 += float(np.sum(policy.hess * (dz[:, rows] * dz[:, cols]) * self._upper_weight))
        self.timers["model"] += time.perf_counter() - start
        return g1, g2

    def rollout(self, it: _Iterate, policy: _Policy, alpha: float) -> tuple[np.ndarray, np.ndarray]:
        """Nonlinear rollout of the policy, the gaps closed by ``alpha``, in one call."""
        start = time.perf_counter()
        self.counts["rollouts"] += 1
        x_next, us = self._rollout(it.xs[0], it.xs[:-1], it.us, alpha * policy.k, policy.K_t, (1.0 - alpha) * it.gaps)
        xs = np.vstack([it.xs[:1], x_next])
        self.timers["forward"] += time.perf_counter() - start
        return xs, us.copy()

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
            from (a previous solution, a neighbour's); ``Problem.cold_start_guess`` when None. The
            first state is replaced by x0, joint angles are pushed inside their
            bounds by ``options.bound_push``, torques are clipped to their box and nodes
            in self-collision are moved toward x0 (``options.repair_depth``).
        functions: the stage functions of this problem (``ocp_functions(problem)`` or
            ``build_ocp_functions(problem, ...)``; built and compiled once per process when
            None); those of another problem's dynamics, weights or clearance are refused.
        compiled: compile to C (cached on disk) the DDP's own sweeps and, when they
            are built here, the stage functions.

    Returns:
        The ``Solution``: ``cost`` is the task cost without the barrier; ``converged``
        is True only when the expected decrease and the gaps met the tolerances at
        the final barrier weight. ``stats`` holds the time per part [s] (``timings_s``: ``derivatives``,
        ``backward``, ``forward``, ``model``) and counters.

    Raises:
        SolverError: functions of another problem, the guess has the wrong shape or non-finite values
            (or ``bound_push`` is half a joint range or more), x0 violates the
            self-collision constraint (its margins must be positive), or the guess does
            with ``repair_depth=None``.
    """
    check_type("problem", problem, Problem)
    check_type("options", options, DDPOptions)
    check_flags(compiled=compiled)
    if functions is None:
        functions = ocp_functions(problem, compiled)
    check_functions(problem, functions)
    if guess is None:
        xs, us = problem.cold_start_guess()
        mu = options.mu_init
    else:
        xs, us = checked_guess(problem, guess)
        mu = options.mu_warm
        push = options.bound_push
        block, lower, upper = problem.state_bounds()
        if not 2 * push < np.min(upper - lower):
            raise SolverError(f"bound_push {push!r} rad must be below half the narrowest joint range, "
                              f"{np.min(upper - lower) / 2:.3g} rad")
        xs[:, block] = np.clip(xs[:, block], lower + push, upper - push)
    xs[0] = problem.x0
    us = np.clip(us, -problem.limits.torque, problem.limits.torque)

    check_clear_start(problem, functions, strict=True)  # before anything is built
    solver = _DDPSolver(problem, functions, options, compiled)
    start = time.perf_counter()
    repaired_nodes = None
    if guess is not None and options.repair_depth is not None:
        xs, deep = repaired(problem, xs, problem.x0, options.repair_depth, REPAIR_MARGIN, compiled=compiled)
        xs, shallow = repaired(problem, xs, problem.x0, 0.0, SHALLOW_REPAIR_MARGIN, compiled=compiled)
        repaired_nodes = deep + shallow
    if solver.collides(xs):
        raise SolverError("the guess violates the self-collision constraint: DDP keeps its iterates "
                          "collision-free and needs a collision-free start (the cold start is; "
                          "repair_depth repairs a guess)")
    it = solver.linearise(xs, us)
    merit = solver.merit(it.xs, it.task, mu)
    reg = options.reg_init
    curvature = options.hessian == "exact"  # this iteration uses the dynamics' curvature
    duality = (2 * solver._bounded.size + functions.nc) * (problem.horizon + 1.0)  # weighted count of bounds
    kappa = options.mu_kappa if options.mu_kappa is not None else (0.1 if functions.nc else 10.0)
    status, converged, iterations = "max_iter", False, 0
    decrement, max_gap, alpha, box_residual = float("nan"), float("nan"), 0.0, float("nan")
    while True:
        if not np.isfinite(merit):
            status = "non_finite"
            break
        policy = solver.backward(it, mu, reg, curvature and it.hess is not None)
        if policy is None:
            if curvature and it.hess is not None:  # the curvature made Q_uu indefinite: Gauss-Newton instead
                curvature = False
                solver.counts["gauss_newton_fallbacks"] += 1
                continue
            reg = reg * options.reg_factor
            if reg > options.reg_max:
                status = "regularisation_limit"
                break
            continue
        g1, g2 = solver.model(it, policy)
        box_residual = policy.box_residual
        decrement = -(g1 + 0.5 * g2)
        max_gap = float(np.abs(it.gaps).max(initial=0.0))
        feasible = max_gap <= options.defect_tol
        stationary = feasible and abs(decrement) <= options.tol * (1.0 + abs(merit))
        if feasible and abs(decrement) <= max(options.tol * (1.0 + abs(merit)), kappa * mu * duality):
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
            with np.errstate(over="ignore", invalid="ignore"):  # a diverging rollout is rejected, not reported
                merit_try = solver.merit(xs_try, functions.cost(xs_try, us_try), mu)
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
            lam = None
            if options.hessian == "exact":
                lam = solver.costate(policy, xs_try[1:] + (1.0 - alpha) * it.gaps - it.xs[1:])
            it = solver.linearise(xs_try, us_try, lam)
            merit = merit_try
            reg = max(options.reg_min, reg / options.reg_factor)
            curvature = options.hessian == "exact"
        elif curvature and it.hess is not None:  # no acceptable step with the curvature: Gauss-Newton instead
            curvature = False
            solver.counts["gauss_newton_fallbacks"] += 1
        else:
            reg = reg * options.reg_factor
            if reg > options.reg_max:
                status = "line_search_failed"
                break
    solve_time = time.perf_counter() - start

    stats = {
        "options": dataclasses.asdict(options),
        "hessian": options.hessian,
        "mu": mu,
        "regularisation": reg,
        "expected_decrease": float(decrement),
        "max_gap": float(max_gap),
        "merit": float(merit),
        "barrier": float(merit - it.task),
        "last_alpha": float(alpha),
        "box_qp_residual": float(box_residual),
        "timings_s": {name: float(value) for name, value in solver.timers.items()},
        **{name: int(value) for name, value in solver.counts.items()},
        **({} if repaired_nodes is None else {"repaired_nodes": repaired_nodes}),
    }
    return evaluate(
        problem, it.xs, it.us, functions,
        cost=it.task, status=status, converged=converged, iterations=iterations,
        solve_time=solve_time, solver="ddp", stats=stats,
    )
