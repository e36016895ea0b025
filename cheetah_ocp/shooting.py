"""Direct multiple shooting of the falling-cat problem, solved by Ipopt or FATROP.

The transcription is built once per problem structure (model, horizon, weights,
limits) and is parametric in the initial state, so one NLP serves many drops.
Decision variables are ordered stage-wise ``w = [x_0, u_0, x_1, u_1, ..., x_N]``
and constraints stage by stage: ``g = [x_1 - F(x_0, u_0), x_0 - x0, h(x_0), x_2 -
F(x_1, u_1), h(x_1), ..., h(x_N)]`` with ``h >= 0`` the self-collision margins (when
the problem has them), the layout FATROP's structure detection expects: each stage's
gap first, then its path constraints. The RK4 step ``F`` is one SX
Function, mapped over the horizon: the graph is one step long, whatever N.
"""

from __future__ import annotations

import contextlib
import dataclasses
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import casadi as ca
import numpy as np

from cheetah_ocp.checks import MAX_THREADS, check_choice, check_count, check_flags, check_tolerance, check_type
from cheetah_ocp.codegen import compiled_library, compiler
from cheetah_ocp.exceptions import GuessError, SolverError, SolverFailedError
from cheetah_ocp.guesses import (
    BoxStart,
    Start,
    box_start_key,
    check_box_start,
    check_clear_start,
    check_repair_depth,
    check_start,
    checked_duals,
    checked_guess,
    repaired_guess,
)
from cheetah_ocp.ocp_functions import OcpFunctions, check_functions, horizon_map, ocp_functions, upper_triangle
from cheetah_ocp.problem import JOINT_ANGLES, Problem
from cheetah_ocp.trajectory import Solution, evaluate

Backend = Literal["ipopt", "fatrop"]


@dataclass(frozen=True)
class ShootingOptions:
    """Options of the multiple-shooting solve.

    Attributes:
        backend: ``"ipopt"`` (MUMPS) or ``"fatrop"``.
        tol: convergence tolerance on the scaled KKT error.
        max_iter: iteration cap.
        threads: threads over which the horizon's stages are evaluated.
        verbose: print the solver's iteration log.
        extra: further solver options, passed as they are.
        start: how a solve without a guess starts when the problem has the
            self-collision constraint: ``"collision_free_box"`` first solves the problem
            in the joint box that is free of self-collision (no constraint needed,
            ``problem.JOINT_BOXES``) and starts from its optimum; ``"rest"`` from
            ``Problem.cold_start_guess``. Measured on the +-90 deg drops, the first
            reached lower optima (cost 1555.9 and 1301.8 against 1564.2 and 1377.6
            from rest) in about as many iterations.
        repair_depth: a guess's nodes whose self-collision margins are below
            ``-repair_depth`` [m] are moved toward x0 until their margins are at least
            ``guesses.REPAIR_MARGIN`` (``guesses.repaired``); None keeps every node.
            Measured with Ipopt on the 20 of the 41 guesses of
            ``experiments/guess_study.py`` that have nodes to repair: as they were, 18
            converged, three of them at higher optima, in 2666 iterations in all;
            repaired, all 20, one at a higher optimum, in 1059 (``docs/solver.md``).
    """

    backend: Backend = "ipopt"
    tol: float = 1e-8
    max_iter: int = 500
    threads: int = 1
    verbose: bool = False
    extra: dict = field(default_factory=dict)
    start: Start = "collision_free_box"
    repair_depth: float | None = 0.02

    def __post_init__(self) -> None:
        check_repair_depth(self.repair_depth)
        check_choice("backend", self.backend, Backend)
        check_start(self.start)
        check_tolerance(tol=self.tol)
        check_count("max_iter", self.max_iter, maximum=2**31 - 1)  # the backends take a 32-bit integer
        check_count("threads", self.threads, 1, maximum=MAX_THREADS)
        check_flags(verbose=self.verbose)
        if not isinstance(self.extra, dict):
            raise SolverError(f"extra must be a dict of solver options, got {type(self.extra).__name__}")
        for key, value in self.extra.items():
            if key in ("tol", "max_iter"):
                raise SolverError(f"extra['{key}']: set {key} by its own field (stats['options'] reports it)")
            if not isinstance(key, str) or not isinstance(value, str | int | float):  # bool is an int
                raise SolverError(f"extra must map option names to strings or numbers, got {key!r}: {value!r}")


@dataclass(frozen=True)
class RawResult:
    """What a transcription solve returns, before it becomes a ``Solution``.

    Attributes:
        xs: states (N+1, 10); us: pair torques (N, 4) [N m].
        cost: objective value; status: the backend's return status.
        converged: the backend reported success.
        iterations: iteration count; solve_time: wall time of the solve [s].
        lam_g, lam_x: multipliers, for warm starts.
        timings: wall time [s] spent in each NLP function and in the backend itself.
        backend_options: the options given to the backend besides ``tol`` and ``max_iter``:
            ``ShootingOptions.extra``, and with multipliers Ipopt's warm-start options.
    """

    xs: np.ndarray
    us: np.ndarray
    cost: float
    status: str
    converged: bool
    iterations: int
    solve_time: float
    lam_g: np.ndarray
    lam_x: np.ndarray
    timings: dict[str, float]
    backend_options: dict[str, str | int | float]


def _sparse_from_triplets(nrow: int, ncol: int, rows: np.ndarray, cols: np.ndarray, values: ca.MX) -> ca.MX:
    """A sparse MX matrix whose entry (rows[i], cols[i]) is values[i]."""
    order = np.lexsort((rows, cols))
    pattern = ca.Sparsity.triplet(nrow, ncol, rows[order].tolist(), cols[order].tolist())
    return ca.sparsity_cast(values[order.tolist()], pattern)


def _placement(rows: np.ndarray, cols: np.ndarray, sub_rows: np.ndarray, sub_cols: np.ndarray) -> ca.DM:
    """The 0/1 matrix that puts entry i of a list (sub_rows, sub_cols) where it is in (rows, cols)."""
    index = [int(np.flatnonzero((rows == r) & (cols == c))[0]) for r, c in zip(sub_rows, sub_cols, strict=True)]
    return ca.DM(ca.Sparsity.triplet(len(rows), len(index), index, list(range(len(index)))), 1.0)


class ShootingNLP:
    """The multiple-shooting NLP of a problem's structure (x0 is a parameter).

    The Jacobian of the constraints and the exact Hessian of the Lagrangian are
    assembled from the per-stage Functions of ``OcpFunctions`` (RK4 Jacobian and
    the Hessian of ``lam' F``), mapped over the horizon, instead of being derived
    by CasADi from the whole graph: the Hessian is block diagonal in the
    stage-wise layout, one dense (nx + nu) block per stage.

    Attributes:
        problem: the problem it was built from (its x0 is only the default).
        functions: the stage functions it uses.
        nlp: the CasADi NLP dict ``{"x", "p", "f", "g"}``.
        lbw, ubw: variable bounds (stage-wise layout).
    """

    def __init__(self, problem: Problem, functions: OcpFunctions | None = None, threads: int = 1,
                 compiled: bool = False) -> None:
        self.problem = problem
        self._compiled = compiled
        self.functions = functions if functions is not None else ocp_functions(problem, compiled)
        check_functions(problem, self.functions)
        fns = self.functions
        nx, nu, N = problem.nx, problem.nu, problem.N
        nz, nc = nx + nu, fns.nc
        self._nw = nz * N + nx
        # Rows of g, FATROP's stage layout: stage k = 0..N-1 holds the gap into x_{k+1}, then
        # (stage 0 only) x_0 - x0, then the self-collision margins of x_k (>= 0); the margins
        # of x_N close the list.
        sizes = np.array([2 * nx + nc] + [nx + nc] * (N - 1) + [nc])
        first = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        gap_rows = first[:N, None] + np.arange(nx)  # (N, nx)
        init_rows = nx + np.arange(nx)
        margin_offset = np.full(N + 1, nx)
        margin_offset[0], margin_offset[N] = 2 * nx, 0
        margin_rows = (first + margin_offset)[:, None] + np.arange(nc)  # (N+1, nc)
        self._ng = int(sizes.sum())
        w = ca.MX.sym("w", self._nw)
        p = ca.MX.sym("x0", nx)
        lam_f = ca.MX.sym("lam_f")
        lam_g = ca.MX.sym("lam_g", self._ng)
        Z = ca.reshape(w[: nz * N], nz, N)
        X = ca.horzcat(Z[:nx, :], w[nz * N:])
        U = Z[nx:, :]

        def mapped(function: ca.Function, n: int = N) -> ca.Function:
            return horizon_map(function, n, threads)

        joints = X[JOINT_ANGLES, :]

        def constraints(gaps: ca.MX, margins: ca.MX | None) -> ca.MX:
            """The constraints from the gaps (nx, N) and the margins (nc, N+1), in the row layout above."""
            if margins is None:
                return ca.vertcat(gaps[:, 0], X[:, 0] - p, ca.vec(gaps[:, 1:]))
            stages = ca.vertcat(gaps, margins[:, :N])
            return ca.vertcat(gaps[:, 0], X[:, 0] - p, margins[:, 0], ca.vec(stages[:, 1:]), margins[:, N])

        # The NLP's own g uses the differentiable graphs (FATROP differentiates it); Ipopt
        # only evaluates g (every derivative is given below), from the compiled functions.
        g = constraints(X[:, 1:] - mapped(fns.step_graph)(X[:, :-1], U),
                        mapped(fns.collision_graph, N + 1)(joints) if nc else None)
        f = ca.sum2(fns.running.map(N)(X[:, :-1], U)) + fns.terminal(X[:, -1])
        self.nlp = {"x": w, "p": p, "f": f, "g": g}
        self._ipopt_nlp = {"x": w, "p": p, "f": f, "g": constraints(
            X[:, 1:] - mapped(fns.step)(X[:, :-1], U), mapped(fns.collision, N + 1)(joints) if nc else None)}
        x_next, jac = mapped(fns.step_jac)(X[:, :-1], U)
        rows, cols, values = [], [], []
        margin = None
        if nc:
            margin, col_jac = mapped(fns.collision_jac, N + 1)(joints)
            # Entry (c, j) of node k's block, k = 0..N, stored as col_jac[c, nu * k + j].
            kk, cc_, jj = np.meshgrid(np.arange(N + 1), np.arange(nc), np.arange(nu), indexing="ij")
            order = np.lexsort((cc_.ravel(), jj.ravel(), kk.ravel()))  # column-major within each block
            rows.append(margin_rows[kk, cc_].ravel()[order])
            cols.append((nz * kk + JOINT_ANGLES.start + jj).ravel()[order])
            values.append(ca.vec(col_jac))
        g_fast = constraints(X[:, 1:] - x_next, margin)

        # Jacobian of g: identity at x_0, then per interval -dF/dz_k and +I at x_{k+1}.
        k = np.arange(N)
        i, j = np.meshgrid(np.arange(nx), np.arange(nz), indexing="ij")  # entry (i, j) of a block
        block_rows = gap_rows[k[:, None, None], i[None]].transpose(0, 2, 1).ravel()
        block_cols = (nz * k[:, None, None] + j[None]).transpose(0, 2, 1).ravel()
        eye_rows = np.concatenate([init_rows, gap_rows.ravel()])
        eye_cols = (nz * np.repeat(np.arange(N + 1), nx) + np.tile(np.arange(nx), N + 1))
        jac_g = _sparse_from_triplets(
            self._ng, self._nw,
            np.concatenate([block_rows, eye_rows, *rows]), np.concatenate([block_cols, eye_cols, *cols]),
            ca.vertcat(-ca.vec(jac), ca.DM.ones(nx * (N + 1)), *values),
        )
        jac_g_fun = ca.Function("nlp_jac_g", [w, p], [g_fast, jac_g], ["x", "p"], ["g", "jac_g_x"])

        # Gradient of f: the weights are constant, so it is linear in w.
        z_des = ca.DM(np.concatenate([problem.x_des, np.zeros(nu)]))
        grad_stages = ca.DM(fns.running_hess) @ (Z - ca.repmat(z_des, 1, N))
        grad_f = ca.vertcat(ca.vec(grad_stages), ca.DM(fns.terminal_hess) @ (X[:, -1] - ca.DM(problem.x_des)))
        grad_f_fun = ca.Function("nlp_grad_f", [w, p], [f, grad_f], ["x", "p"], ["f", "grad_f_x"])

        # Upper triangle of the Hessian of lam_f f + lam_g' g, block diagonal.
        triu_r, triu_c = upper_triangle(nz)  # as step_hess returns it
        running_triu = ca.DM(fns.running_hess[triu_r, triu_c])
        lam_next = ca.reshape(lam_g[gap_rows.ravel().tolist()], nx, N)
        stage_blocks = lam_f * ca.repmat(running_triu, 1, N) - mapped(fns.step_hess)(X[:, :-1], U, lam_next)
        tr_r, tr_c = upper_triangle(nx)
        terminal_block = lam_f * ca.DM(fns.terminal_hess[tr_r, tr_c])
        if nc:
            # mu' d2(margins) of node k lands on the joint entries of block k (k = N: terminal).
            mu = ca.reshape(lam_g[margin_rows.ravel().tolist()], nc, N + 1)
            col_hess = mapped(fns.collision_hess, N + 1)(joints, mu)
            jr, jc = (index + JOINT_ANGLES.start for index in upper_triangle(nu))
            to_stage, to_terminal = _placement(triu_r, triu_c, jr, jc), _placement(tr_r, tr_c, jr, jc)
            stage_blocks = stage_blocks + to_stage @ col_hess[:, :-1]
            terminal_block = terminal_block + to_terminal @ col_hess[:, -1]
        hess = _sparse_from_triplets(
            self._nw, self._nw,
            np.concatenate([(nz * k[:, None] + triu_r[None]).ravel(), nz * N + tr_r]),
            np.concatenate([(nz * k[:, None] + triu_c[None]).ravel(), nz * N + tr_c]),
            ca.vertcat(ca.vec(stage_blocks), terminal_block),
        )
        hess_fun = ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [hess],
                               ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        # The stage functions may be compiled (no CasADi derivatives), so every
        # derivative the solver needs is given and multipliers of p are not asked for.
        self._derivatives = {"jac_g": jac_g_fun, "grad_f": grad_f_fun, "hess_lag": hess_fun,
                             "calc_lam_p": False, "no_nlp_grad": True}

        block, lower, upper = problem.state_bounds()  # the joint angles, and the rates with speed bounds
        lb_x, ub_x = np.full(nx, -np.inf), np.full(nx, np.inf)
        lb_x[block], ub_x[block] = lower, upper
        torque = problem.limits.torque
        lb_stage, ub_stage = np.concatenate([lb_x, -torque]), np.concatenate([ub_x, torque])
        self.lbw = np.concatenate([np.tile(lb_stage, N), lb_stage[:nx]])
        self.ubw = np.concatenate([np.tile(ub_stage, N), ub_stage[:nx]])
        self._equality = np.ones(self._ng, bool)
        self._equality[margin_rows.ravel()] = False
        self.lbg = np.zeros(self._ng)
        self.ubg = np.where(self._equality, 0.0, np.inf)
        self._solvers: dict[tuple, ca.Function] = {}

    def pack(self, xs: np.ndarray, us: np.ndarray) -> np.ndarray:
        """Stack states (N+1, nx) and inputs (N, nu) into the stage-wise vector w."""
        N = self.problem.N
        return np.concatenate([np.hstack([xs[:N], us]).ravel(), xs[N]])

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Split w into states (N+1, nx) and inputs (N, nu)."""
        nx, nu, N = self.problem.nx, self.problem.nu, self.problem.N
        stages = np.asarray(w[: (nx + nu) * N]).reshape(N, nx + nu)
        xs = np.vstack([stages[:, :nx], np.asarray(w[(nx + nu) * N:]).reshape(1, nx)])
        return xs, stages[:, nx:].copy()

    def solver(self, options: ShootingOptions) -> ca.Function:
        """The CasADi solver of this NLP for the given backend (built once, cached)."""
        key = (options.backend, options.tol, options.max_iter, options.verbose,
               tuple(sorted(options.extra.items())))
        if key not in self._solvers:
            self._solvers[key] = self._build_solver(options)
        return self._solvers[key]

    def _build_solver(self, options: ShootingOptions) -> ca.Function:
        if options.backend == "ipopt":
            opts = {
                "ipopt.tol": options.tol,
                "ipopt.max_iter": options.max_iter,
                "ipopt.linear_solver": "mumps",
                "ipopt.hessian_approximation": "exact",
                # Measured on the +-90 deg drops in the collision-free box (2026-12-14): the
                # objective (~1e3) scaled by 1e-3 and the adaptive barrier without its monotone
                # fallback take the fewest iterations (about 35-65, against 140-340 with
                # Ipopt's defaults).
                "ipopt.obj_scaling_factor": 1e-3,
                "ipopt.mu_strategy": "adaptive",
                "ipopt.adaptive_mu_globalization": "never-monotone-mode",
                "ipopt.print_level": 5 if options.verbose else 0,
                "ipopt.sb": "yes",
                "print_time": options.verbose,
                **self._derivatives,
            }
            opts.update({f"ipopt.{k}": v for k, v in options.extra.items()})
            return ca.nlpsol("falling_cat_ipopt", "ipopt", self._ipopt_nlp, opts)
        opts = {  # FATROP (ShootingOptions knows no other backend)
            "structure_detection": "auto",
            "equality": self._equality.tolist(),
            "fatrop.tol": options.tol,
            "fatrop.max_iter": options.max_iter,
            "fatrop.print_level": 10 if options.verbose else 0,
            "print_time": options.verbose,
        }
        opts.update({f"fatrop.{k}": v for k, v in options.extra.items()})
        solver = ca.nlpsol("falling_cat_fatrop", "fatrop", self.nlp, opts)
        if not self._compiled or compiler() is None:
            return solver
        # FATROP derives its own derivatives from the NLP graph: compile them all.
        with tempfile.TemporaryDirectory() as tmp, contextlib.chdir(tmp):
            solver.generate_dependencies("falling_cat_fatrop.c")  # a bare name: CasADi writes to cwd
            library = compiled_library(Path(tmp) / "falling_cat_fatrop.c", "cheetah_ocp_fatrop_nlp")
        return ca.nlpsol("falling_cat_fatrop", "fatrop", str(library), opts)

    def solve(
        self,
        x0: np.ndarray,
        options: ShootingOptions = ShootingOptions(),
        guess: tuple[np.ndarray, np.ndarray] | None = None,
        duals: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> RawResult:
        """Solve from initial state x0 (10,), from a guess (xs, us) or from scratch.

        Args:
            x0: initial state [rad, rad/s].
            options: backend and tolerances.
            guess: states (N+1, 10) and inputs (N, 4) to start from;
                ``Problem.cold_start_guess`` when None.
            duals: (lam_g, lam_x) of an earlier solve, for an Ipopt warm start (refused with FATROP).

        Returns:
            The raw result; ``converged`` is True only when the backend met ``tol``: Ipopt's
            ``Solve_Succeeded`` (not ``Solved_To_Acceptable_Level``, which CasADi also counts as
            a success: met to Ipopt's looser ``acceptable_tol``), FATROP's success flag.

        Raises:
            SolverError: x0, the guess or the duals have the wrong shape or values, or x0
                violates the self-collision constraint.
            SolverFailedError: the backend raised an error (no result).
        """
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.problem.nx,) or not np.all(np.isfinite(x0)):
            raise SolverError(f"x0 must be {self.problem.nx} finite numbers, got shape {x0.shape}")
        xs, us = checked_guess(self.problem, guess if guess is not None
                               else self.problem.with_initial_state(x0).cold_start_guess())
        if duals is not None:
            duals = checked_duals(duals, {"lam_g": (self._ng,), "lam_x": (self._nw,)}, "Ipopt")
        if duals is not None and options.backend != "ipopt":
            raise GuessError(f"{options.backend} takes no multipliers (duals): only Ipopt's warm start does")
        check_clear_start(self.problem, self.functions, x0=x0)
        w0 = np.clip(self.pack(np.asarray(xs, float), np.asarray(us, float)), self.lbw, self.ubw)
        args = {"x0": w0, "p": x0, "lbx": self.lbw, "ubx": self.ubw, "lbg": self.lbg, "ubg": self.ubg}
        solver_options = options
        if duals is not None and options.backend == "ipopt":
            args["lam_g0"], args["lam_x0"] = duals
            extra = {"warm_start_init_point": "yes", "mu_init": 1e-6, "warm_start_bound_push": 1e-9,
                     "warm_start_mult_bound_push": 1e-9, "warm_start_slack_bound_push": 1e-9,
                     "mu_strategy": "monotone", **options.extra}
            solver_options = ShootingOptions(**{**options.__dict__, "extra": extra})
        try:
            solver = self.solver(solver_options)
        except RuntimeError as exc:  # CasADi refuses an option of ``extra``
            raise SolverError(f"{options.backend} refused its options: {_last_line(exc)}") from None
        start = time.perf_counter()
        try:
            out = solver(**args)
        except RuntimeError as exc:  # CasADi's wrapping of an exception inside the backend
            raise SolverFailedError(f"{options.backend} raised an error, no solution: {_last_line(exc)}") from None
        elapsed = time.perf_counter() - start
        stats = solver.stats()
        status = stats.get("return_status", "unknown")
        if status == "Invalid_Option":  # Ipopt did not run (an unavailable linear solver, a value out of range)
            raise SolverError(f"{options.backend} refused its options: {status} (see its extra options)")
        xs_opt, us_opt = self.unpack(np.asarray(out["x"]).ravel())
        return RawResult(
            xs=xs_opt,
            us=us_opt,
            cost=float(out["f"]),
            status=_status(status),
            converged=bool(stats.get("success", False)) and (options.backend != "ipopt" or status == "Solve_Succeeded"),
            iterations=int(stats.get("iter_count", 0)),
            solve_time=elapsed,
            lam_g=np.asarray(out["lam_g"]).ravel(),
            lam_x=np.asarray(out["lam_x"]).ravel(),
            timings=_timings(stats, elapsed),
            backend_options=dict(solver_options.extra),
        )


#: FATROP's return flags by number (its ``IpSolverReturnFlag``, FATROP 1.1 as CasADi 3.8 ships it)
FATROP_RETURN_FLAGS = ("Success", "MaxIterExceeded", "StopAtTinyStep", "StopAtAcceptablePoint", "LocalInfeasibility",
                       "FeasiblePointFound", "DivergingIterates", "ErrorInStepComputation", "InvalidOption",
                       "InternalError", "Unknown")


def _status(status: object) -> str:
    """A backend's return status as text: Ipopt's names it, FATROP's is a number (named here)."""
    if isinstance(status, int):
        name = FATROP_RETURN_FLAGS[status] if 0 <= status < len(FATROP_RETURN_FLAGS) else "unknown"
        return f"{name} (return flag {status})"
    return str(status)


def _last_line(error: Exception) -> str:
    """The last non-empty line of an error's message (CasADi's hold the backend's reason last)."""
    return next((line.strip() for line in reversed(str(error).splitlines()) if line.strip()), "")


def _timings(stats: dict, elapsed: float) -> dict[str, float]:
    """Wall time per NLP function (``t_wall_nlp_hess_l`` -> ``hess_l``) and the rest [s]."""
    parts = {key[len("t_wall_nlp_"):]: float(value) for key, value in stats.items()
             if key.startswith("t_wall_nlp_") and value > 0}
    parts["backend_and_linear_algebra"] = max(0.0, elapsed - sum(parts.values()))
    return parts


_NLP_CACHE: dict[tuple[str, bool, int], ShootingNLP] = {}


def shooting_nlp(problem: Problem, compiled: bool = True, threads: int = 1) -> ShootingNLP:
    """The NLP of a problem's structure, built once per process and fingerprint.

    Args:
        problem: the problem; problems that differ only in x0 share one NLP.
        compiled: compile the stage functions to C (cached on disk).
        threads: threads over which stages are evaluated.
    """
    key = (problem.structure_fingerprint(), compiled, threads)
    if key not in _NLP_CACHE:
        _NLP_CACHE[key] = ShootingNLP(problem, ocp_functions(problem, compiled), threads=threads, compiled=compiled)
    return _NLP_CACHE[key]


def collision_free_box_start(problem: Problem, options: ShootingOptions = ShootingOptions(),
                             compiled: bool = True) -> BoxStart | None:
    """The first stage of the default cold start: the drop in the collision-free box, solved alike.

    ``Problem.in_collision_free_box`` solved by the same backend and options from its cold
    start guess. None when the problem has no such box (no self-collision constraint, or
    x0 outside the box).
    """
    inner = problem.in_collision_free_box()
    if inner is None:
        return None
    first = shooting_nlp(inner, compiled=compiled, threads=options.threads).solve(inner.x0, options)
    return BoxStart(first.xs, first.us, first.status, first.converged, first.iterations, first.solve_time,
                    first.cost, box_start_key(problem, options))


def solve_shooting(
    problem: Problem,
    options: ShootingOptions = ShootingOptions(),
    guess: tuple[np.ndarray, np.ndarray] | None = None,
    duals: tuple[np.ndarray, np.ndarray] | None = None,
    compiled: bool = True,
    box_start: BoxStart | None = None,
) -> Solution:
    """Solve a falling-cat problem by direct multiple shooting.

    Args:
        problem: the problem (its x0 is the drop).
        options: backend (Ipopt or FATROP), tolerance, iterations, threads.
        guess: states (N+1, 10) and torques (N, 4) to start from (a previous
            solution, a network's prediction); from scratch when None, as
            ``options.start`` says (its iterations and time are counted in the result's).
            Its first state is set to x0 and its nodes in deep self-collision are moved
            toward x0 (``options.repair_depth``; with None the guess is used as it is).
        duals: ``(lam_g, lam_x)``, ``Solution.duals`` of a neighbouring Ipopt solve (Ipopt only: FATROP refuses them).
        compiled: compile the stage functions to C (cached on disk).
        box_start: the first stage of the cold start (``collision_free_box_start`` with these
            options), when already solved: the solve starts from it instead of solving it
            again. Only without a guess and with ``options.start`` ``"collision_free_box"``
            (``check_box_start``).

    Returns:
        The ``Solution``; ``converged`` is False when the backend did not succeed.
        ``stats["repaired_nodes"]``: how many of the guess's nodes were repaired;
        ``stats["backend_options"]``: the backend's options besides ``tol`` and ``max_iter``
        (with multipliers, Ipopt's warm-start options).

    Raises:
        SolverError: a guess, duals or box start of the wrong shape or values, x0 in collision, or
            arguments of other types.
        SolverFailedError: the backend raised an error and returned no solution.
    """
    check_type("problem", problem, Problem)
    check_type("options", options, ShootingOptions)
    check_flags(compiled=compiled)
    stats: dict = {"options": dataclasses.asdict(options)}
    iterations, solve_time = 0, 0.0
    check_box_start(problem, box_start, guess, options)
    if guess is not None and options.repair_depth is not None:
        guess, stats["repaired_nodes"], solve_time = repaired_guess(problem, guess, options.repair_depth, compiled)
    if guess is None and options.start == "collision_free_box" and box_start is None:
        box_start = collision_free_box_start(problem, options, compiled)
    if box_start is not None:
        guess = box_start.xs, box_start.us
        iterations, solve_time = box_start.iterations, box_start.solve_time
        stats["start"] = box_start.stats
    nlp = shooting_nlp(problem, compiled=compiled, threads=options.threads)
    raw = nlp.solve(problem.x0, options, guess=guess, duals=duals)
    stats["timings_s"], stats["backend_options"] = raw.timings, raw.backend_options
    return evaluate(
        problem, raw.xs, raw.us, nlp.functions,
        cost=raw.cost, status=raw.status, converged=raw.converged, iterations=iterations + raw.iterations,
        solve_time=solve_time + raw.solve_time, solver=options.backend, stats=stats, duals=(raw.lam_g, raw.lam_x),
    )

