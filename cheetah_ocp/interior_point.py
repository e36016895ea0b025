"""A primal-dual interior-point method for the falling-cat problem, Newton steps by Riccati recursion.

The multiple-shooting NLP of ``shooting`` (states and torques of every node are
variables, the RK4 gaps ``F(x_k, u_k) - x_{k+1}`` are equality constraints), solved
without a sparse linear solver: every inequality ``c(z) >= 0`` (torque bounds, joint
bounds, self-collision margins) gets a slack ``s > 0`` and a multiplier ``lam > 0``, and
the primal-dual Newton system of the barrier problem is condensed stage by stage
(``Sigma = lam / s``) into a linear-quadratic optimal control problem, solved by one
Riccati sweep. That sweep and the linear rollout are ``mapaccum``s of SX stage
Functions (shared with ``ddp``) compiled to C as whole loops; the derivatives of all
stages are one mapped call of the compiled stage functions. Nothing runs in Python per stage.

- Hessian: the cost's (constant), the barrier's ``J' Sigma J``, the margins'
  curvature ``-lam' d2 h`` at the nodes within ``curvature_distance`` of contact, and
  the dynamics' curvature ``nu' d2 F``: of the explicit midpoint step by default
  (``"midpoint"``: it differs from RK4's by O(dt^3)), or RK4's own (``"exact"``), or
  none (``"gauss_newton"``, definite by construction). With ``"midpoint"`` the Newton
  system also takes the midpoint step's Jacobian (relative difference from RK4's
  3e-6 to 3e-5), while the gaps, the stationarity ``grad + (dF/dz)' nu`` and the
  stopping test use RK4's (its adjoint, one reverse sweep), and the gradient of the
  Newton system gets ``(dF/dz - dF_mid/dz)' nu``: so the iterates converge to the
  KKT point of the RK4 transcription (an adjoint-corrected inexact Newton method).
  Once the barrier weight is at its final value (``tol / 10``) the Newton system takes
  RK4's Jacobian (one more compiled call an iteration): near an optimum with large
  multipliers the inexact iteration need not contract (the 150 deg drop in the
  collision-free box came within 5e-8 of the tolerance, then wandered until ``max_iter``).
  It also does so for the rest of the solve once a line search finds no acceptable trial
  of the midpoint Jacobian's step (that iteration is then taken again, before any
  feasibility step). After ``exact_after`` iterations at one barrier weight (a crawl) the
  run takes RK4's curvature too, as ``"exact"`` does, to its end.
  The four are one compiled Function, the midpoint step's derivatives by the chain rule
  through the midpoint: 32.3k instructions a stage (46.1k with CasADi's derivatives of the
  composed step, both with common subexpressions merged; 79.1k with RK4's Jacobian). Regularised by ``delta I`` until
  every ``Q_uu`` of the sweep is definite (Ipopt's inertia correction, read from the
  Riccati pivots).
- Globalisation: Ipopt's filter line search (Wachter and Biegler 2006) on the
  infeasibility ``|gaps|_1 + |c - s|_1`` and the barrier objective ``f - mu sum log s``,
  fraction to the boundary for slacks and multipliers; where it fails, a feasibility
  step instead of Ipopt's restoration phase (``feasibility_step``), and where no step is
  found at all, a restart at a larger barrier weight (``restart``). A trial's margins are
  evaluated only where it passes the filter without them (``margin_infeasibility``).
- Screening (``_Screen``): once the barrier weight is at most ``screen_mu``, each node's
  margin of a pair of bodies farther than ``screen_distance`` from contact leaves the
  iteration (no slack, no multiplier, not evaluated) until a Lipschitz bound from where it
  was last evaluated says it may have come within half that distance; it joins again at the
  next iterate if it is then closer than the distance. Before convergence every margin is
  evaluated, and the iteration goes on with all of them if a screened one is negative. The
  margins' values and gradients are evaluated pair by pair (``OcpFunctions.pair_margins``,
  ``pair_margin_jacs``), only at the working entries and at those the bound no longer covers.
- Barrier: Fiacco-McCormick (monotone) updates ``mu <- max(tol / 10, min(kappa mu,
  mu^theta))`` (``mu_factor``, ``mu_superlinear``) once the barrier problem's KKT error
  is below ``10 mu``.
- Stops when the KKT error of the original problem (stationarity, scaled as Ipopt
  does; gaps and slacks; complementarity) is below ``tol``.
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
from cheetah_ocp.codegen import compiled_mapaccums, made_parts
from cheetah_ocp.dynamics import MIDPOINT_TABLEAU, explicit_rk_derivatives, rk4
from cheetah_ocp.exceptions import SolverError
from cheetah_ocp.guesses import (
    BoxStart,
    Start,
    box_start_key,
    check_box_start,
    check_clear_start,
    check_repair_depth,
    check_start,
    checked_duals,
    repaired_guess,
)
from cheetah_ocp.ocp_functions import (
    OcpFunctions,
    block_entries,
    horizon_map,
    ocp_functions,
    upper_entries,
    upper_triangle,
)
from cheetah_ocp.problem import JOINT_ANGLES, Problem
from cheetah_ocp.riccati import Buffered, backward_sweep, buffered_sweeps, model_stage, riccati_stage
from cheetah_ocp.trajectory import Solution, evaluate

IPHessian = Literal["midpoint", "exact", "gauss_newton"]


@dataclass(frozen=True)
class InteriorPointOptions:
    """Options of the Riccati interior-point solve.

    The figures of ``hessian``, ``curvature_distance`` and ``mu_box_start`` were measured
    with the box stage of the cold start solved to ``tol`` (before ``box_start_tol``).

    Attributes:
        hessian: the dynamics' curvature (see the module): ``"midpoint"``, ``"exact"``
            or ``"gauss_newton"``. Measured on the +-90 deg drops (default start, both
            stages): midpoint 129 / 128 iterations in 1.5 / 1.7 s, exact 126 / 126 in
            3.1 / 3.2 s; Gauss-Newton did not converge (500 iterations per stage).
        curvature_distance: the margins' curvature is evaluated only at the nodes
            where a margin (or its slack) is below this [m] (40 us a node; farther it
            is dropped).
            Measured on the +-90 deg drops (default start, both stages): 0.01 m took
            129 / 128 iterations in 1.5 / 1.8 s, 0.005 m 137 / 127 in 1.7 / 1.7 s,
            every node 137 / 125 in 2.1 / 2.3 s; none 190 at +90 and a line-search
            failure at -90.
        curvature_reuse: a node's margins' Hessians are evaluated again once its joints
            have moved this far [rad] (infinity norm) since they were, and kept until then,
            weighed by the current multipliers (the gradients stay exact); 0 evaluates
            them afresh at every iteration. Measured on 13
            drops (-90 to 90 deg every 15 deg, 2026-12-17): 0.01 took 1089 / 450 iterations
            cold / warm in all, in 29.0 / 14.0 s, against 1089 / 471 in 30.8 / 16.4 s with
            0 (every near node evaluated at each iteration), and 0.05 1098 / 451; at +90 deg
            warm 840 evaluations against 2675, the same 27 iterations.
        tol: tolerance on the scaled KKT error.
        max_iter: iteration cap of each stage (the collision-free box of a cold start, then
            the problem). Measured on the 24 drops of ``compare_solvers.py --set beyond``
            (2026-12-17): 1000 converged 20 (the hardware model in all 18; 150 deg in the
            mechanical box took 664 iterations), 500 converged 18 (17).
        mu_init: initial barrier weight (of the scaled objective).
        mu_warm: initial barrier weight when a guess is given.
        mu_box_start: initial barrier weight of the solve that starts from the
            collision-free box's optimum (``start="collision_free_box"``). Measured on
            the +-90 deg drops: 1e-3 took 129 / 128 iterations in all, 1e-4 183 / 215
            and 1e-2 156 / 126.
        box_start_tol: tolerance on the scaled KKT error of that first solve in the
            collision-free box: its solution only starts the constrained problem, and its
            optimum presses the joints against the box's bounds, which the constrained
            solve must leave. Measured (2026-12-16): over 13 drops (-90 to 90 deg every 15
            deg, the same optima within 0.06 in cost) 1e-3 took 1098 iterations in all
            (+-90 deg: 122 / 96), 1e-4 1274, 0.03 / 0.1 / 0.3 789 / 840 / 846, the box
            solved to ``tol`` 1381 (129 / 128); on the 24 drops of ``compare_solvers.py
            --set beyond`` 1e-3 converged in 19 (the hardware model in all 18) in 105 s, the
            box solved to ``tol`` in 18 (17) in 144 s, while 0.03 converged in 14 (12) and
            1e-4 missed 3 of the 5 hardest: the iterations to the constrained optimum from a
            loose start scatter. Re-measured on 2026-12-17 (the code of the eighth session,
            ``max_iter`` 500; see ``docs/solver_history.md``, "Ninth session"): 1e-3 / 3e-3 / 1e-2
            converged in 16 / 15 / 14 of the 24 (hardware 16 / 15 / 14 of 18); 13 drops
            1083 / 989 / 934 iterations (+-90 deg: 115 / 97, 99 / 103, 91 / 92).
        mu_factor: linear factor of the barrier decrease.
        mu_superlinear: superlinear power of the barrier decrease (Ipopt's is 1.5).
            Measured on 13 drops (-90 to 90 deg every 15 deg): 1.25 took 1423
            iterations in all, 1.5 1715, 1.1 / 1.2 / 1.3 1610 / 1652 / 1608.
        cost_scale: the objective is multiplied by this (the cost is about 1e3).
        bound_push: slacks start at least this far from zero.
        dual_floor: a warm start's multipliers (``duals``) start at least at this times
            ``mu / s``, mu the start's barrier weight (``mu_warm`` with a guess), s their
            slacks: a neighbouring optimum's multipliers of the inequalities away from their
            bounds are about its final barrier weight over
            their slacks, 1e4 times below ``mu_warm``'s, and the Newton system, which weighs
            each by ``lambda / s``, then ignores the barrier's curvature there: full steps
            toward those bounds raise the barrier objective and the filter cuts them. 0 takes
            the multipliers as they are. Measured on 13 drops (-90 to 90 deg every 15 deg,
            warm with duals from the drop 5 deg closer to level, 2026-12-18): 0.1 took 421
            iterations in all (+-90 deg: 22 / 43), 0.03 / 0.3 / 1 423 / 433 / 432, 0 457 (23 /
            57); all converged.
        threads: threads over which the stage derivatives are evaluated.
        verbose: print one line per iteration.
        start: how a solve without a guess starts when the problem has the
            self-collision constraint: ``"collision_free_box"`` first solves
            ``Problem.in_collision_free_box`` (from rest, to ``box_start_tol``) and
            starts from its solution, as ``shooting`` does from its optimum; ``"rest"``
            from ``Problem.cold_start_guess``.
        repair_depth: a guess's nodes whose self-collision margins are below
            ``-repair_depth`` [m] are moved toward x0 until their margins are at least
            ``guesses.REPAIR_MARGIN`` (``guesses.repaired``); None keeps every node.
            Measured on the 41 guesses of ``experiments/guess_study.py`` (optima with
            joint errors of 0.05-0.5 rad; 20 with nodes to repair, margins down to -79 mm):
            as they were, 7 ended in line-search failures; repaired, all 41 converged,
            within 1.7 of the optimum's cost (the unrepaired ones as before).
        screen_distance: a node's self-collision margin (of one pair of bodies) above this [m]
            is screened out of the iteration until a bound says it may have come within half
            of it (``_Screen``); None evaluates every margin at every iterate. Measured
            (2026-12-17, screened once mu <= 1e-4): 0.1 took 107 / 99 iterations cold at +-90
            deg in 1.03 / 1.07 s, against 113 / 96 in 1.31 / 1.18 s with None, and warm with
            duals 21 / 49 in 0.24 / 0.58 s against 23 / 49 in 0.34 / 0.77 s; 0.05 111 / 96 cold,
            24 / 60 warm. On the 24 drops of ``compare_solvers.py --set beyond`` 0.1, 0.05 and
            None all converged in 20 (the hardware model in 18).
        screen_mu: margins are screened out once the barrier weight is at most this (at the
            start and at each decrease): the barrier's push on a far margin, ``mu / h`` times
            its gradient, is then small, and the iterates follow about the same path as with
            every margin. Measured at +-90 deg (screen distance 0.1 m, 2026-12-17): 1e-4 took
            107 / 99 iterations cold against 113 / 96 with every margin; 1e-3 144 / 126 (and
            a costlier optimum at +90), 3e-4 a line-search failure at +90; 1e-5 and 1e-6 the
            iterations of every margin, with fewer margins screened.
        restarts: where no step is found (no definite regularisation up to 1e10, or no
            acceptable point of the line search and then of the feasibility step), the
            iteration starts again from the current states and torques at barrier
            weight ``restart_mu`` (if larger): the bounds' slacks and multipliers centred as at
            a start (without a warm start's ``dual_floor``), the gaps' multipliers kept, the
            regularisation and the filter's entries cleared; at most this many times in a run,
            then ``regularisation_limit`` or ``line_search_failed``. A light stand-in for
            Ipopt's restoration phase; solves that do not fail are not touched. Measured
            (2026-12-18) on the guess of ``experiments/guess_study.py`` that failed (-90 deg,
            "0.50 #2", line search failed after 55 iterations): converged to the optimum
            (1301.84) in 153 iterations with ``restart_mu`` 1e-2 (167 with 1e-3, 159 with 0.1).
        restart_mu: the barrier weight of a restart (of the scaled objective).
        exact_after: with ``hessian="midpoint"``, after this many iterations at one barrier
            weight (counted again after each decrease and restart) the run goes on with the
            exact RK4 curvature and Jacobian (``"exact"``, about twice the time an
            iteration) to its end, restarts included; None never. Each stage of a cold start
            (the collision-free box's too) is a run of its own. Such a crawl is where
            the midpoint step's curvature, an approximation of RK4's, is too coarse: without
            armature (the paper model) the legs are fast. Measured on the 24 drops of
            ``compare_solvers.py --set beyond`` (2026-12-22): 100 converged in 23 of 24
            against 20 with None (the paper model in the mechanical box 5 of 6 against 2;
            the hardware model 18 of 18 both ways). 7 hardware drops took other numbers of
            iterations (a switch in one of their stages): 4 reached the same optima (the mechanical box's 150 deg
            drop 681 against 693), 3 others: 9339.16 against 9344.48 (mechanical box, -170
            deg), 2285.01 against 2194.80 (paper box, +90 deg; Ipopt's is 2281.43) and
            13945.00 against 13893.84 (paper box, -170 deg). The 13 drops from -90 to 90 deg
            never switch (cold, warm and warm with duals: 1050 / 456 / 392 iterations, as
            with None); the 41 guesses of ``experiments/guess_study.py`` all converge either
            way. With 30 (measured with a prototype) the paper model converged in 5 of 6,
            but the hardware model's +90 deg cold solve took 127 iterations against 107.
    """

    hessian: IPHessian = "midpoint"
    curvature_distance: float = 0.01
    curvature_reuse: float = 0.01
    tol: float = 1e-8
    max_iter: int = 1000
    mu_init: float = 1e-1
    mu_warm: float = 1e-5
    mu_box_start: float = 1e-3
    box_start_tol: float = 1e-3
    mu_factor: float = 0.2
    mu_superlinear: float = 1.25
    cost_scale: float = 1e-3
    bound_push: float = 1e-2
    dual_floor: float = 0.1
    threads: int = 2
    verbose: bool = False
    start: Start = "collision_free_box"
    repair_depth: float | None = 0.02
    screen_distance: float | None = 0.1
    screen_mu: float = 1e-4
    restarts: int = 3
    restart_mu: float = 1e-2
    exact_after: int | None = 100

    def __post_init__(self) -> None:
        check_choice("hessian", self.hessian, IPHessian)
        check_nonnegative(curvature_distance=self.curvature_distance, curvature_reuse=self.curvature_reuse,
                          dual_floor=self.dual_floor)
        check_flags(verbose=self.verbose)
        check_start(self.start)
        check_positive(mu_init=self.mu_init, mu_warm=self.mu_warm, mu_box_start=self.mu_box_start,
                       screen_mu=self.screen_mu, bound_push=self.bound_push, cost_scale=self.cost_scale)
        check_tolerance(tol=self.tol, box_start_tol=self.box_start_tol)
        check_positive(mu_factor=self.mu_factor, mu_superlinear=self.mu_superlinear)
        if not (self.mu_factor < 1 < self.mu_superlinear):
            raise SolverError(f"mu_factor must be in (0, 1) and mu_superlinear > 1, got {self.mu_factor} and "
                              f"{self.mu_superlinear}")
        check_count("max_iter", self.max_iter)
        check_count("threads", self.threads, 1, maximum=MAX_THREADS)
        check_count("restarts", self.restarts)
        if self.exact_after is not None:
            check_count("exact_after", self.exact_after, 1)
        check_positive(restart_mu=self.restart_mu)
        check_repair_depth(self.repair_depth)
        if self.screen_distance is not None:
            check_positive(screen_distance=self.screen_distance)


@dataclass
class _Point:
    """An iterate: states, torques, slacks and multipliers of both groups of inequalities."""

    xs: np.ndarray  # (N+1, nx)
    us: np.ndarray  # (N, nu)
    s_u: np.ndarray  # (N, 2 nu): torque bounds of stages 0..N-1
    s_q: np.ndarray  # (N, n_bounds + nc): state bounds (joint angles, and rates with speed bounds), margins, nodes 1..N
    lam_u: np.ndarray
    lam_q: np.ndarray
    nu_dyn: np.ndarray  # (N, nx): multipliers of the gaps into nodes 1..N


_SWEEPS: dict[tuple, list[ca.Function]] = {}


def _sweeps(nx: int, nu: int, N: int, compiled: bool) -> list[ca.Function]:
    """The Riccati sweep and the linear rollout (no box on the inputs) over N stages, built (and compiled) once."""
    key = (nx, nu, N, compiled)
    if key not in _SWEEPS:
        _SWEEPS[key] = compiled_mapaccums(lambda: [riccati_stage(nx, nu, box_iter=None), model_stage(nx, nu)], N,
                                          "cheetah_ocp_ip" if compiled else None, {"nx": nx, "nu": nu})
    return _SWEEPS[key]


_MIDPOINT: dict[tuple[str, bool], ca.Function] = {}


def _midpoint_derivatives(problem: Problem, functions: OcpFunctions, compiled: bool) -> ca.Function:
    """``(x, u, nu) -> (x_next, dF_mid/dz, (dF/dz)' nu, h)``: RK4's step and adjoint, the midpoint step's derivatives.

    ``F_mid = x + dt f(x + dt/2 f(x, u), u)`` is the explicit midpoint step, whose
    derivatives differ from RK4's by O(dt^3); ``h`` is the upper triangle of the Hessian
    of ``nu' F_mid(x, u)`` w.r.t. z = (x, u) (in the order of ``upper_triangle(nz)``).
    Both by the chain rule through the midpoint (``dynamics.explicit_rk_derivatives``):
    32.3k instructions a stage against 46.1k with CasADi's derivatives of the composed
    step (both with common subexpressions merged; 55.6k without, as before), about 3.6
    against 5.2 ms for 500 stages on two threads (2026-12-17, medians of three runs in
    turn). One SX Function, so that the compiler shares f's evaluations and derivatives.
    """
    key = (problem.dynamics_fingerprint(), compiled)
    if key not in _MIDPOINT:
        def build() -> tuple[list[tuple[list[ca.Function], str]], dict]:
            nx, nu, dt, f = problem.nx, problem.nu, problem.dt, functions.dynamics.f
            x, u, lam = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("nu", nx)
            z = ca.vertcat(x, u)
            _, jac_midpoint, hess = explicit_rk_derivatives(f, x, u, lam, dt, MIDPOINT_TABLEAU)
            x_next = rk4(f, x, u, dt)
            function = ca.Function("cat_step_adjoint_midpoint_derivatives", [x, u, lam],
                                   [x_next, jac_midpoint, ca.jtimes(x_next, z, lam, True),
                                    upper_entries(hess, nx + nu)], ["x", "u", "nu"],
                                   ["x_next", "jac_midpoint", "adjoint", "hess_upper"], {"cse": True})
            return [([function], "cheetah_ocp_midpoint")], {}

        (functions,), _ = made_parts([({"part": "midpoint", "dynamics": problem.dynamics_fingerprint()}, build)],
                                    compiled)[0]
        _MIDPOINT[key] = functions[0]
    return _MIDPOINT[key]


#: The margins are evaluated over a multiple of this many nodes (padded): a map of each
#: size is built once (about 0.1 ms).
_MARGIN_CHUNK = 4
#: ... and over the threads from this many nodes on, serially below: a threaded map costs
#: about 50 us a call more, which one pair's margin does not repay on few nodes, and all
#: six margins' Hessians (about 38 us a node) do. Measured (2026-12-18, serial / threaded):
#: a pair's values at 62 nodes 0.16 / 0.18 ms, at 124 0.28 / 0.21 ms; with its gradient at
#: 31 nodes 0.12 / 0.12 ms, at 62 0.23 / 0.19 ms; all margins' Hessians at 8 nodes 0.31 /
#: 0.30 ms, at 32 1.20 / 0.72 ms, at 64 2.41 / 1.42 ms.
_THREADED_FROM = {"pair": 64, "all": 8}


class _Evaluator:
    """The mapped stage Functions of one problem, evaluated on numpy arrays."""

    def __init__(self, problem: Problem, functions: OcpFunctions, options: InteriorPointOptions,
                 compiled: bool) -> None:
        N, nx, nu, nc = problem.N, problem.nx, problem.nu, functions.nc
        nz = nx + nu
        self.N, self.n_upper = N, nz * (nz + 1) // 2

        def mapped(function: ca.Function, n: int = N) -> ca.Function:
            return horizon_map(function, n, options.threads)

        self.step = Buffered(mapped(functions.step), [(N, nx), (N, nu)], [(N, nx)])
        shapes = [(N, nx), (N, nu), (N, nx)]
        if options.hessian == "midpoint":
            self.step_derivatives = Buffered(mapped(_midpoint_derivatives(problem, functions, compiled)), shapes,
                                             [(N, nx), (N, nz, nx), (N, nz), (N, self.n_upper)])
        self.step_jac = Buffered(mapped(functions.step_jac), shapes[:2], [(N, nx), (N, nz, nx)])
        if options.hessian != "gauss_newton":  # midpoint: for ``exact_after``
            self.step_hess = Buffered(mapped(functions.step_hess), shapes, [(N, self.n_upper)])
        self.mapped = mapped
        if nc:
            # kind -> (Function, the shape of each output at one node, threaded from this many nodes)
            every, pair = _THREADED_FROM["all"], _THREADED_FROM["pair"]
            self._margin_functions = {
                "values": (functions.collision, [(nc,)], every),
                "hessians": (functions.collision_hessians, [(nc, nu * (nu + 1) // 2)], every),
                **{("values", j): (g, [()], pair) for j, g in enumerate(functions.pair_margins)},
                **{("jacobian", j): (g, [(), (nu,)], pair) for j, g in enumerate(functions.pair_margin_jacs)}}
            self._on_nodes: dict[tuple, Buffered] = {}
        self.riccati, self.model = buffered_sweeps(*_sweeps(nx, nu, N, compiled), nx, nu, N)

    def dynamics(self, xs: np.ndarray, us: np.ndarray, nu: np.ndarray, hessian: IPHessian,
                 rk4_jacobian: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """RK4 steps (N, nx), the Newton system's Jacobians transposed (N, nz, nx), RK4's adjoint, the curvature.

        The Jacobians are RK4's, or the midpoint step's with ``hessian="midpoint"`` unless
        ``rk4_jacobian``; the adjoint ``(dF/dz)' nu`` (N, nz) is RK4's; the curvature
        (N, n_upper) that of ``nu' F``, F as ``hessian`` says (zero for Gauss-Newton).
        """
        if hessian == "midpoint":
            x_next, jac_t, adjoint, curvature = (out.copy() for out in self.step_derivatives(xs, us, nu))
            if rk4_jacobian:
                jac_t = self.step_jac(xs, us)[1].copy()
            return x_next, jac_t, adjoint, curvature
        x_next, jac_t = (out.copy() for out in self.step_jac(xs, us))
        curvature = (self.step_hess(xs, us, nu)[0].copy() if hessian == "exact" else
                     np.zeros((self.N, self.n_upper)))
        return x_next, jac_t, (jac_t @ nu[:, :, None])[:, :, 0], curvature

    def margins(self, kind: Literal["values", "jacobian", "hessians"], joints: np.ndarray,
                pair: int | None = None) -> list[np.ndarray]:
        """The margins [m] at n <= N nodes' joints (n, nu) [rad], or their derivatives (copies).

        ``"values"``: (n, nc); ``"hessians"``: the upper triangle of each margin's Hessian
        (n, nc, nu (nu + 1) / 2). With ``pair`` j, that margin alone: ``"values"`` (n,),
        ``"jacobian"`` the values and the gradients (n, nu).
        Evaluated by a map over the smallest multiple of ``_MARGIN_CHUNK`` nodes that holds
        them (padded), over the threads from ``_THREADED_FROM`` nodes on (a pair's, or all).
        """
        n, nu = joints.shape
        if pair is not None:
            kind = (kind, pair)
        function, outputs, threaded_from = self._margin_functions[kind]
        if n == 0:
            return [np.zeros((0, *shape)) for shape in outputs]
        size = min(self.N, _MARGIN_CHUNK * -(-n // _MARGIN_CHUNK))
        if (kind, size) not in self._on_nodes:
            self._on_nodes[kind, size] = Buffered(self.mapped(function, size) if size >= threaded_from
                                                  else function.map(size), [(size, nu)],
                                                  [(size, *shape) for shape in outputs])
        padded = np.repeat(joints[:1], size, axis=0)
        padded[:n] = joints
        return [out[:n].copy() for out in self._on_nodes[kind, size](padded)]


#: The margins' slack, and their value, at a screened node: any positive constant [m].
_SCREENED = 1.0


def _margin_lipschitz(functions: OcpFunctions, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Each joint's largest effect on each margin [m/rad] (nc, nu): 1.5 times the largest ``|d h_j / d q_i|``.

    Sampled at 2048 joint configurations drawn uniformly from the joint box widened by 0.5
    rad (within +-pi); zero where a margin does not depend on a joint (a pair of the trunk and
    a front leg on the hind joints). For the default URDF the largest sampled gradient is
    0.48 m/rad (the front hip), about the length of the lever it turns.
    """
    n, nu = 2048, len(lower)
    low, high = np.maximum(lower, -np.pi) - 0.5, np.minimum(upper, np.pi) + 0.5
    q = low + (high - low) * np.random.default_rng(0).random((n, nu))
    jac = np.asarray(functions.collision_jac.map(n)(q.T)[1]).reshape(functions.nc, nu, n, order="F")
    return 1.5 * np.abs(jac).max(axis=2)


class _Screen:
    """Which margins of which nodes are constraints of the iteration: the working (node, pair) entries.

    A node's margin (of one pair of bodies) above the screen distance d is screened out: it is
    not evaluated and enters neither the Newton system nor the line search (slack and value
    ``_SCREENED``, multiplier zero). A bound keeps it positive: from the joints q_ref where it
    was last evaluated, ``h_j(q) >= h_j(q_ref) - L_j' |q - q_ref|`` (L from
    ``_margin_lipschitz``). Where that bound falls below d / 2 the margin is evaluated again;
    if it is then below d, it joins the working entries at the next iterate
    (``_InteriorPoint.admit``). The margins cost most of an iteration; at the optima of the
    +-90 deg drops 85-87 % of the (node, pair) entries are above 10 cm, 76-81 % of the work
    (weighed by the pairs' terms).
    """

    def __init__(self, N: int, nu: int, lipschitz: np.ndarray | None) -> None:
        self.lipschitz = lipschitz  # (nc, nu)
        nc = 0 if lipschitz is None else len(lipschitz)
        self.working = np.ones((N, nc), dtype=bool)
        self.q_ref = np.full((N, nc, nu), np.nan)
        self.h_ref = np.full((N, nc), np.nan)

    def reset(self) -> None:
        """Every entry working, none evaluated."""
        self.working[:] = True
        self.q_ref[:] = self.h_ref[:] = np.nan

    def to_evaluate(self, q: np.ndarray, distance: float | None) -> np.ndarray:
        """The entries (mask (N, nc)) whose margins must be evaluated at joints q (N, nu) [rad]."""
        if distance is None:
            return np.ones_like(self.working)
        with np.errstate(invalid="ignore"):  # NaN: never evaluated
            bound = self.h_ref - (np.abs(q[:, None, :] - self.q_ref) * self.lipschitz).sum(axis=2)
            guaranteed = bound >= 0.5 * distance
        return self.working | ~guaranteed

    def record(self, evaluated: np.ndarray, q: np.ndarray, margins: np.ndarray, distance: float | None) -> np.ndarray:
        """Note the margins (N, nc) [m] evaluated (mask) at joints q (N, nu); the screened ones below distance."""
        new = evaluated & ~self.working
        self.q_ref[new] = np.broadcast_to(q[:, None, :], self.q_ref.shape)[new]
        self.h_ref[new] = margins[new]
        return new & (self.h_ref < distance) if distance is not None else new

    def screen_out(self, entries: np.ndarray, q: np.ndarray, margins: np.ndarray) -> None:
        """Screen out the entries (mask (N, nc)), whose margins (N, nc) at joints q (N, nu) are known there."""
        self.working &= ~entries
        self.q_ref[entries] = np.broadcast_to(q[:, None, :], self.q_ref.shape)[entries]
        self.h_ref[entries] = margins[entries]


class _InteriorPoint:
    """The iteration for one problem structure: evaluations, Newton step, line search (reused across solves)."""

    def __init__(self, problem: Problem, functions: OcpFunctions, options: InteriorPointOptions,
                 compiled: bool) -> None:
        self.functions, self.options = functions, options
        self.N, self.nx, self.nu, self.nc = problem.N, problem.nx, problem.nu, functions.nc
        self.nz = self.nx + self.nu
        self.ev = _Evaluator(problem, functions, options, compiled)
        self.hessian: IPHessian = options.hessian  # the run's (reset by _solver); exact_after may switch it
        lim = problem.limits
        self.torque = lim.torque
        self.q_lower, self.q_upper = lim.joint_lower, lim.joint_upper
        # The state bounds: of the joint angles, and with speed bounds of the joint rates too.
        self.block, self.block_lower, self.block_upper = problem.state_bounds()
        width = self.block_lower.size
        self.n_bounds = 2 * width  # the columns of the state bounds in c_q, before the margins'
        self.scale = options.cost_scale
        # Jacobians of the bound rows w.r.t. the block's variables: [I; -I].
        eye = np.eye(width)
        self.bound_jac = np.vstack([eye, -eye])  # (2 width, width)
        self.joint_entries, *self.joint_pairs = block_entries(self.nz, self.block)
        self.hess4 = upper_triangle(self.nu)  # the order of collision_hessians's entries
        self.box = np.hstack([np.full((self.N, self.nu), -np.inf), np.full((self.N, self.nu), np.inf)])
        self.screen = _Screen(self.N, self.nu, _margin_lipschitz(functions, self.q_lower, self.q_upper)
                              if self.nc else None)
        # the last evaluation of the margins: joints q, the (node, pair) entries evaluated, their
        # margins and Jacobians (NaN and zero elsewhere; None without Jacobians), the screened entries
        # it found below the screen distance (to admit)
        self.margin_cache: dict | None = None
        # (joints where each node's margins' Hessians were evaluated (N, nu), those Hessians (N, nc, 10))
        self.hessian_cache: tuple[np.ndarray, np.ndarray] | None = None
        # dynamics: steps, Jacobians, curvature; margins: the margins' values, Jacobians and curvature
        # (with the constraint values and cost gradient) at the iterates, the trials' in line_search
        self.timers = {"dynamics": 0.0, "margins": 0.0, "riccati": 0.0, "line_search": 0.0}
        self.counts = {"riccati_sweeps": 0, "trial_points": 0, "mu_updates": 0, "feasibility_steps": 0, "restarts": 0,
                       "exact_iterations": 0, "margin_hessians": 0, "midpoint_line_search_failures": 0,
                       "margin_evaluations": 0, "admitted_margins": 0, "screen_failures": 0}

    def reset_caches(self) -> None:
        """Forget the margins and Hessians kept from earlier iterates (a new run): every margin working."""
        self.margin_cache = None
        if self.nc:
            self.screen.reset()
        self.hessian_cache = (np.full((self.N, self.nu), np.nan),
                              np.zeros((self.N, self.nc, self.nu * (self.nu + 1) // 2)))

    # --- constraint values -------------------------------------------------------------
    def constraints(self, xs: np.ndarray, us: np.ndarray,
                    margins: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Gaps (N, nx), torque-bound values (N, 2 nu), state-bound and margin values (N, n_bounds + nc).

        Without ``margins``, the last holds the state bounds only (N, n_bounds).
        """
        q = xs[1:, JOINT_ANGLES]
        return (self.ev.step(xs[:-1], us)[0] - xs[1:],
                *self.inequalities(us, xs[1:, self.block],
                                   self.margins(q, jacobian=False)[0] if self.nc and margins else None))

    def inequalities(self, us: np.ndarray, block: np.ndarray,
                     margins: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Torque-bound values (N, 2 nu) [N m]; state-bound values and margins [m] (N, n_bounds + nc).

        The state bounds are of the states' ``block``: the joint angles [rad], and with speed
        bounds the joint rates [rad/s] too.
        """
        parts = [block - self.block_lower, self.block_upper - block] + ([margins] if margins is not None else [])
        return np.hstack([us + self.torque, self.torque - us]), np.hstack(parts)

    # --- the Newton step -----------------------------------------------------------------
    def linearise(self, p: _Point, rk4_jacobian: bool = False) -> dict:
        """Constraint values and first derivatives at p, and the scaled cost gradient.

        ``rk4_jacobian``: the Newton system takes RK4's Jacobian also with ``hessian="midpoint"``.
        """
        start = time.perf_counter()
        fns, N, nu = self.functions, self.N, self.nu
        x_next, jac_t, adjoint, dyn_curvature = self.ev.dynamics(p.xs[:-1], p.us, p.nu_dyn, self.hessian,
                                                                 rk4_jacobian)
        self.timers["dynamics"] += time.perf_counter() - start
        start = time.perf_counter()
        q = p.xs[1:, JOINT_ANGLES]
        width = self.bound_jac.shape[1]
        J_q = np.broadcast_to(self.bound_jac, (N, self.n_bounds, width))  # w.r.t. the state's block
        margin = None
        if self.nc:
            margin, margin_jac_t = self.margins(q, jacobian=True)  # w.r.t. the joint angles, the block's first
            J_q = np.concatenate([J_q, np.pad(margin_jac_t.transpose(0, 2, 1), ((0, 0), (0, 0), (0, width - nu)))],
                                 axis=1)
        c_u, c_q = self.inequalities(p.us, p.xs[1:, self.block], margin)
        lin = {
            "gaps": x_next - p.xs[1:],
            "jac_t": jac_t,
            "rk4_jacobian": rk4_jacobian or self.hessian != "midpoint",
            "adjoint": adjoint,
            # what makes the Newton system's fixed point RK4's KKT point (zero with RK4's Jacobians)
            "correction": adjoint - (jac_t @ p.nu_dyn[:, :, None])[:, :, 0],
            "dyn_curvature": dyn_curvature,
            "c_u": c_u,
            "c_q": c_q,
            "J_q": np.ascontiguousarray(J_q),
            "grad": self.scale * fns.running_grad(p.xs[:-1], p.us),
            "grad_N": self.scale * fns.terminal_grad(p.xs[-1]),
        }
        self.timers["margins"] += time.perf_counter() - start
        return lin

    def stationarity(self, p: _Point, lin: dict) -> float:
        """Largest entry of the gradient of the Lagrangian w.r.t. the free variables (x_0 is fixed)."""
        nx, nu = self.nx, self.nu
        r = lin["grad"] + lin["adjoint"]
        r[1:, :nx] -= p.nu_dyn[:-1]
        r[:, nx:] -= p.lam_u[:, :nu] - p.lam_u[:, nu:]
        joint_force = (p.lam_q[:, None, :] @ lin["J_q"])[:, 0]  # (N, block width) on nodes 1..N
        r[1:, self.block] -= joint_force[:-1]
        r_N = lin["grad_N"] - p.nu_dyn[-1]
        r_N[self.block] -= joint_force[-1]
        return float(max(np.abs(r[1:, :nx]).max(initial=0.0), np.abs(r[:, nx:]).max(), np.abs(r_N).max()))

    def margin_curvature(self, p: _Point, lin: dict) -> np.ndarray:
        """The margins' curvature ``-lam' d2 h`` on nodes 1..N (N, nu, nu), zero far from contact.

        Each margin's Hessian is evaluated at the nodes within ``curvature_distance`` of
        contact, and kept for the next iterations while the node's joints stay within
        ``curvature_reuse`` of where it was evaluated; the current multipliers weigh them.
        (The dynamics' curvature comes with the linearisation, ``lin["dyn_curvature"]``.)
        """
        start = time.perf_counter()
        margins = np.zeros((self.N, self.nu, self.nu))
        if self.nc:
            margins_now = np.minimum(lin["c_q"][:, self.n_bounds:], p.s_q[:, self.n_bounds:])
            near = np.flatnonzero(margins_now.min(axis=1) < self.options.curvature_distance)
            if len(near):
                q = p.xs[near + 1, JOINT_ANGLES]
                kept_q, kept = self.hessian_cache
                with np.errstate(invalid="ignore"):  # NaN: never evaluated
                    fresh = ~(np.abs(q - kept_q[near]).max(axis=1) < self.options.curvature_reuse)
                if np.any(fresh):
                    kept[near[fresh]] = self.ev.margins("hessians", q[fresh])[0]
                    kept_q[near[fresh]] = q[fresh]
                    self.counts["margin_hessians"] += int(np.count_nonzero(fresh))
                upper = np.einsum("nc,nce->ne", -p.lam_q[near, self.n_bounds:], kept[near])
                rows, cols = self.hess4
                block = np.zeros((len(near), self.nu, self.nu))
                block[:, rows, cols] = upper
                block[:, cols, rows] = upper
                margins[near] = block
        self.timers["margins"] += time.perf_counter() - start
        return margins

    def condense(self, p: _Point, lin: dict, mu: float, margin_curvature: np.ndarray) -> dict:
        """The barrier problem's Newton system at p condensed into the sweep's inputs, but for ``delta``.

        Computed once per iteration; ``newton_step`` adds the regularisation of each trial.
        """
        start = time.perf_counter()
        nx, nu = self.nx, self.nu
        sigma_u, sigma_q = p.lam_u / p.s_u, p.lam_q / p.s_q
        r_u, r_q = lin["c_u"] - p.s_u, lin["c_q"] - p.s_q
        gamma_u = mu / p.s_u - sigma_u * r_u
        gamma_q = mu / p.s_q - sigma_q * r_q
        J_q = lin["J_q"]
        joint_grad = -(gamma_q[:, None, :] @ J_q)[:, 0]  # (N, block width), nodes 1..N
        joint_hess = (J_q * sigma_q[:, :, None]).transpose(0, 2, 1) @ J_q  # nodes 1..N
        joint_hess[:, :nu, :nu] += margin_curvature  # the margins' act on the joint angles
        lz = lin["grad"] + lin["correction"]
        lz[:, nx:] -= gamma_u[:, :nu] - gamma_u[:, nu:]
        lz[1:, self.block] += joint_grad[:-1]
        h_upper = lin["dyn_curvature"].copy()
        rows, cols = self.joint_pairs
        h_upper[1:, self.joint_entries] += joint_hess[:-1, rows, cols]
        lx_N = lin["grad_N"].copy()
        lx_N[self.block] += joint_grad[-1]
        self.timers["riccati"] += time.perf_counter() - start
        return {"sigma_u": sigma_u, "sigma_q": sigma_q, "r_u": r_u, "r_q": r_q, "lz": lz,
                "torque_diag": sigma_u[:, :nu] + sigma_u[:, nu:], "h_upper": h_upper,
                "lx_N": lx_N, "joint_hess_N": joint_hess[-1]}

    def newton_step(self, p: _Point, lin: dict, mu: float, delta: float, system: dict) -> dict | None:
        """The condensed Newton step of the barrier problem by one Riccati sweep; None if not definite.

        ``system``: ``condense``'s terms at p; ``delta I`` is added to the Hessian.
        """
        start = time.perf_counter()
        N, nx = self.N, self.nx
        fns = self.functions
        sigma_u, sigma_q, r_u, r_q = system["sigma_u"], system["sigma_q"], system["r_u"], system["r_q"]
        J_q, lx_N = lin["J_q"], system["lx_N"]
        h_diag = np.tile(self.scale * np.diag(fns.running_hess) + delta, (N, 1))
        h_diag[:, nx:] += system["torque_diag"]
        Hxx_N = self.scale * fns.terminal_hess + delta * np.eye(nx)
        Hxx_N[self.block, self.block] += system["joint_hess_N"]
        lq = backward_sweep(self.ev.riccati, lx_N, Hxx_N, lin["jac_t"], lin["gaps"], system["lz"], h_diag,
                            system["h_upper"], self.box, 0.0)
        self.counts["riccati_sweeps"] += 1
        if lq is None:
            self.timers["riccati"] += time.perf_counter() - start
            return None
        dx_next, du = self.ev.model(np.zeros(nx), lin["jac_t"], lq.k, lq.K_t, lin["gaps"])
        dxs = np.vstack([np.zeros((1, nx)), dx_next])
        nu_qp = lq.Vx[1:] + (lq.Vxx[1:] @ dxs[1:, :, None])[:, :, 0]  # nodes 1..N
        d_block = dxs[1:, self.block]
        ds_u = np.hstack([du, -du]) + r_u
        ds_q = (J_q @ d_block[:, :, None])[:, :, 0] + r_q
        step = {
            "dxs": dxs, "dus": du.copy(), "ds_u": ds_u, "ds_q": ds_q,
            "dlam_u": mu / p.s_u - p.lam_u - sigma_u * ds_u,
            "dlam_q": mu / p.s_q - p.lam_q - sigma_q * ds_q,
            "nu_qp": nu_qp,
            "slope": float(np.sum(lin["grad"] * np.hstack([dxs[:-1], du])) + lin["grad_N"] @ dxs[-1]
                           - mu * (np.sum(ds_u / p.s_u) + np.sum(ds_q / p.s_q))),
        }
        self.timers["riccati"] += time.perf_counter() - start
        return step

    def measures(self, xs: np.ndarray, us: np.ndarray, s_u: np.ndarray, s_q: np.ndarray, mu: float,
                 values: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> tuple[float, float]:
        """The filter's two measures of a point: infeasibility ``|gaps|_1 + |c - s|_1`` and barrier objective.

        ``values``: the point's (gaps, c_u, c_q) when known, evaluated otherwise; a c_q of
        the joint bounds only (no margins) gives the infeasibility without the margins'.
        """
        if values is None:
            self.counts["trial_points"] += 1
            values = self.constraints(xs, us)
        gaps, c_u, c_q = values
        infeasibility = float(np.abs(gaps).sum() + np.abs(c_u - s_u).sum()
                              + np.abs(c_q - s_q[:, :c_q.shape[1]]).sum())
        barrier = -mu * float(np.log(s_u).sum() + np.log(s_q).sum())
        return infeasibility, self.scale * self.functions.cost(xs, us) + barrier

    def kkt_errors(self, p: _Point, lin: dict, mu: float) -> tuple[float, float]:
        """Ipopt's scaled KKT errors of the problem and of the barrier problem at mu; records the parts.

        Stationarity is scaled by ``s_d`` (all multipliers), complementarity by ``s_c`` (those
        of the inequalities), both ``max(100, mean |multiplier|) / 100``.
        """
        stat = self.stationarity(p, lin)
        primal = float(max(np.abs(lin["gaps"]).max(), np.abs(lin["c_u"] - p.s_u).max(),
                           np.abs(lin["c_q"] - p.s_q).max()))
        inequality = np.abs(p.lam_u).sum() + np.abs(p.lam_q).sum()
        count = p.lam_u.size + p.lam_q.size
        s_d = max(100.0, (inequality + np.abs(p.nu_dyn).sum()) / (count + p.nu_dyn.size)) / 100.0
        s_c = max(100.0, inequality / count) / 100.0
        compl_u, compl_q = p.s_u * p.lam_u, p.s_q * p.lam_q
        self.errors = {"stationarity": stat, "primal": primal,
                       "complementarity": float(max(compl_u.max(), compl_q.max()))}
        barrier_q = np.abs(compl_q - mu)
        if self.nc:
            barrier_q[:, self.n_bounds:][~self.screen.working] = 0.0  # screened: not constraints of the iteration
        barrier = max(np.abs(compl_u - mu).max(), barrier_q.max())
        return (max(stat / s_d, primal, self.errors["complementarity"] / s_c),
                max(stat / s_d, primal, barrier / s_c))

    def regularised_step(self, p: _Point, lin: dict, mu: float,
                         system: dict) -> dict | None:
        """The Newton step from ``condense``'s system, with the smallest definite ``delta I`` (Ipopt's rule).

        After a regularised iteration the first trial is ``delta_last / 3``, not zero (as Ipopt
        does once it has found the Hessian degenerate): from the first regularised iteration
        on, every step is regularised, ``delta`` shrinking by 3 an iteration (down to
        ``1e-20 cost_scale``) and growing again where a trial is not definite. Measured on
        13 drops (-90 to 90 deg): 19.4 s in all against 21.1 s when zero is tried first.
        """
        previous, self.delta = self.delta, 0.0
        if previous == 0.0:
            step = self.newton_step(p, lin, mu, 0.0, system)
            if step is not None:
                return step
        scale = self.options.cost_scale
        delta = 1e-4 * scale if self.delta_last == 0 else max(1e-20 * scale, self.delta_last / 3)
        while delta < 1e10:
            step = self.newton_step(p, lin, mu, delta, system)
            if step is not None:
                self.delta = self.delta_last = delta
                return step
            delta *= 8 if self.delta_last else 100
        return None

    def feasibility_step(self, p: _Point, lin: dict, mu: float, margin_curvature: np.ndarray,
                         tau: float) -> tuple[float, tuple, dict] | None:
        """When the line search fails: a step toward the linearised constraints, or None.

        The Newton step without the objective's gradient (in the metric of the same,
        definite, Hessian), backtracked from the fraction to the boundary until it reduces
        the infeasibility by 0.1 %: a cheap stand-in for Ipopt's restoration phase.
        Measured: it rescued the warm start of the +90 deg drop from the unshifted
        neighbouring optimum (no multipliers), whose line search failed after 7
        iterations; it does not rescue starts whose links overlap.

        Returns:
            (alpha, trial point, step), or None when no such step exists.
        """
        flat = {**lin, "grad": np.zeros_like(lin["grad"]), "grad_N": np.zeros_like(lin["grad_N"]),
                "correction": np.zeros_like(lin["correction"])}
        step = self.newton_step(p, flat, mu, self.delta, self.condense(p, flat, mu, margin_curvature))
        if step is None:
            return None
        theta, _ = self.measures(p.xs, p.us, p.s_u, p.s_q, mu, (lin["gaps"], lin["c_u"], lin["c_q"]))
        alpha = min(_fraction_to_boundary(p.s_u, step["ds_u"], tau), _fraction_to_boundary(p.s_q, step["ds_q"], tau))
        while alpha > 1e-8:
            trial = (p.xs + alpha * step["dxs"], p.us + alpha * step["dus"],
                     p.s_u + alpha * step["ds_u"], p.s_q + alpha * step["ds_q"])
            with np.errstate(over="ignore", invalid="ignore"):
                theta_t, phi_t = self.measures(*trial, mu)
            if np.isfinite(phi_t) and theta_t <= (1 - 1e-3) * theta:
                self.counts["feasibility_steps"] += 1
                return alpha, trial, step
            alpha *= 0.5
        return None

    def margin_infeasibility(self, xs: np.ndarray, s_q: np.ndarray, jacobian: bool) -> float:
        """``|margins - their slacks|_1`` of states xs (N+1, nx), slacks s_q (N, n_bounds + nc).

        With ``jacobian``, the margins' Jacobian is evaluated with them and kept for
        ``linearise`` (the first trial of a line search is most often accepted). Infinite
        where a screened margin has come within a fifth of the screen distance: a margin
        joins the working ones only at an iterate, so its slack must start positive.
        """
        cache = self.evaluated_margins(xs[1:, JOINT_ANGLES], jacobian)
        joining = cache["joining"]
        if np.any(joining) and cache["values"][joining].min() < 0.2 * self.options.screen_distance:
            return np.inf
        return float(np.abs(self._working_values(cache) - s_q[:, self.n_bounds:]).sum())

    def restart(self, p: _Point, lin: dict, mu: float, filter_: _Filter) -> float:
        """Start the iteration again at p (``InteriorPointOptions.restarts``); returns the new barrier weight.

        The barrier weight rises to ``restart_mu``, slacks and multipliers are centred at
        p's constraint values (``centred``), the regularisation and the filter start afresh.
        """
        self.counts["restarts"] += 1
        mu = max(mu, self.options.restart_mu)
        p.s_u, p.s_q, p.lam_u, p.lam_q = self.centred(lin["c_u"], lin["c_q"], mu)
        self.delta = self.delta_last = 0.0
        filter_.reset()
        return mu

    def centred(self, c_u: np.ndarray, c_q: np.ndarray,
                mu: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Slacks and multipliers (s_u, s_q, lam_u, lam_q) as at a start, from constraint values c_u, c_q.

        Slacks at the values, at least ``bound_push``; multipliers ``mu / s`` (``_SCREENED``
        and zero at the screened margins). The gaps' multipliers are not the bounds'.
        """
        s_u, s_q = np.maximum(c_u, self.options.bound_push), np.maximum(c_q, self.options.bound_push)
        lam_u, lam_q = mu / s_u, mu / s_q
        if self.nc:
            screened = ~self.screen.working
            s_q[:, self.n_bounds:][screened], lam_q[:, self.n_bounds:][screened] = _SCREENED, 0.0
        return s_u, s_q, lam_u, lam_q

    # --- the screened margins --------------------------------------------------------------
    def margins(self, q: np.ndarray, jacobian: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """The margins (N, nc) [m] at joints q (N, nu) [rad], and with ``jacobian`` their Jacobians transposed.

        ``_SCREENED`` and zero Jacobians at the screened entries (``evaluated_margins``).
        """
        cache = self.evaluated_margins(q, jacobian)
        jac_t = np.where(self.screen.working[:, None, :], cache["jac_t"], 0.0) if jacobian else None
        return self._working_values(cache), jac_t

    def _working_values(self, cache: dict) -> np.ndarray:
        """The margins of an evaluation (N, nc) [m], ``_SCREENED`` at the screened entries."""
        return np.where(self.screen.working, cache["values"], _SCREENED)

    def evaluated_margins(self, q: np.ndarray, jacobian: bool) -> dict:
        """The evaluation of the margins at joints q (N, nu) [rad] (``margin_cache``), made if not at hand.

        Evaluated, pair by pair, at the working entries and at the screened ones whose bound
        no longer holds (``_Screen``), or taken from the last evaluation where it was at q and
        holds what is asked (with ``jacobian``, the Jacobians). NaN and zero Jacobians at the
        entries not evaluated.
        """
        cache, working = self.margin_cache, self.screen.working
        same_q = cache is not None and np.array_equal(cache["q"], q)
        if not (same_q and (cache["jac_t"] is not None or not jacobian) and np.all(cache["evaluated"][working])):
            distance = self.options.screen_distance
            evaluated = self.screen.to_evaluate(q, distance)
            if same_q:  # again at q, for Jacobians: the screened margins found there to join are
                evaluated |= cache["joining"]  # evaluated again (their bounds, now from q, would skip them)
            values = np.full((self.N, self.nc), np.nan)
            jac_t = np.zeros((self.N, self.nu, self.nc)) if jacobian else None
            for pair in range(self.nc):
                nodes = np.flatnonzero(evaluated[:, pair])
                out = self.ev.margins("jacobian" if jacobian else "values", q[nodes], pair)
                values[nodes, pair] = out[0]
                if jacobian:
                    jac_t[nodes, :, pair] = out[1]
            self.counts["margin_evaluations"] += int(np.count_nonzero(evaluated))
            cache = self.margin_cache = {"q": q.copy(), "evaluated": evaluated, "values": values, "jac_t": jac_t,
                                         "joining": self.screen.record(evaluated, q, values, distance)}
        return cache

    def screen_out(self, p: _Point, c_q: np.ndarray, lin: dict | None = None) -> None:
        """Screen out the margins at p (from the constraint values c_q) above the screen distance.

        ``lin``: p's linearisation, whose values and Jacobians of those margins become the
        screened ones'.
        """
        distance = self.options.screen_distance
        if not self.nc or distance is None:
            return
        margins = c_q[:, self.n_bounds:]
        far = self.screen.working & (margins > distance)
        self.screen.screen_out(far, p.xs[1:, JOINT_ANGLES], margins.copy())
        p.s_q[:, self.n_bounds:][far], p.lam_q[:, self.n_bounds:][far] = _SCREENED, 0.0
        if lin is not None:
            lin["c_q"][:, self.n_bounds:][far] = _SCREENED
            lin["J_q"][:, self.n_bounds:, :][far] = 0.0
        self.margin_cache = None

    def admit(self, p: _Point, mu: float) -> bool:
        """Make the screened margins at p below the screen distance working; whether there were any.

        Their slacks start at the margins (at least ``bound_push``), their multipliers at
        ``mu / slack``. The margins' Jacobians at p are evaluated (or kept from the line
        search) for the next linearisation.
        """
        if not self.nc:
            return False
        joining = self.evaluated_margins(p.xs[1:, JOINT_ANGLES], jacobian=True)["joining"]
        if not np.any(joining):
            return False
        self.screen.working |= joining
        self.counts["admitted_margins"] += int(np.count_nonzero(joining))
        slack = np.maximum(self.margin_cache["values"][joining], self.options.bound_push)
        p.s_q[:, self.n_bounds:][joining], p.lam_q[:, self.n_bounds:][joining] = slack, mu / slack
        self.margin_cache["joining"] = np.zeros_like(joining)
        return True

    def unscreen(self, p: _Point, mu: float) -> bool:
        """Make every margin working, evaluated at p; whether the screened ones were all >= 0.

        Slacks start at the margins (at least ``bound_push``), multipliers at ``mu / slack``:
        the iterate of the whole problem, with positive multipliers for a warm start.
        """
        screened = ~self.screen.working
        if not np.any(screened):
            return True
        nodes = np.flatnonzero(screened.any(axis=1))
        margins = np.full((self.N, self.nc), np.nan)
        margins[nodes] = self.ev.margins("values", p.xs[nodes + 1, JOINT_ANGLES])[0]
        self.counts["margin_evaluations"] += int(np.count_nonzero(screened))
        self.screen.working[:] = True
        slack = np.maximum(margins[screened], self.options.bound_push)
        p.s_q[:, self.n_bounds:][screened], p.lam_q[:, self.n_bounds:][screened] = slack, mu / slack
        self.margin_cache = None
        return bool(margins[screened].min() >= 0)

    def line_search(self, p: _Point, lin: dict, step: dict, mu: float, alpha_max: float,
                    filter_: _Filter) -> tuple[float, tuple] | None:
        """Backtracking from alpha_max until the filter accepts: (alpha, trial point), or None."""
        start = time.perf_counter()
        theta, phi = self.measures(p.xs, p.us, p.s_u, p.s_q, mu, (lin["gaps"], lin["c_u"], lin["c_q"]))
        filter_.bounds(theta)
        alpha, result, first = alpha_max, None, True
        while alpha > 1e-12:
            trial = xs, us, _, s_q = (p.xs + alpha * step["dxs"], p.us + alpha * step["dus"],
                                      p.s_u + alpha * step["ds_u"], p.s_q + alpha * step["ds_q"])
            self.counts["trial_points"] += 1
            with np.errstate(over="ignore", invalid="ignore"):
                theta_t, phi_t = self.measures(*trial, mu, self.constraints(xs, us, margins=False))
                if self.nc:  # the margins only add to theta_t: evaluated where the trial may pass
                    theta_t = (theta_t + self.margin_infeasibility(xs, s_q, jacobian=first)
                               if filter_.acceptable(theta, phi, theta_t, phi_t, alpha, step["slope"]) else np.inf)
            if filter_.accepts(theta, phi, theta_t, phi_t, alpha, step["slope"]):
                result = alpha, trial
                break
            alpha, first = 0.5 * alpha, False
        self.timers["line_search"] += time.perf_counter() - start
        return result

    def run(self, xs: np.ndarray, us: np.ndarray, mu: float,
            duals: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> tuple[_Point, str, bool, int, dict]:
        """Iterate from (xs, us) (x_0 = x0) at barrier weight mu, with the multipliers ``duals`` if given.

        Returns:
            The last iterate, the status, whether it converged, the iteration count
            and the final KKT errors and barrier weight.
        """
        self.reset_caches()
        _, c_u, c_q = self.constraints(xs, us)
        p = _Point(xs, us, *self.centred(c_u, c_q, mu), nu_dyn=np.zeros((self.N, self.nx)))
        if duals is not None:
            p.nu_dyn, p.lam_u, p.lam_q = (np.array(d, dtype=float) for d in duals)
            floor = self.options.dual_floor * mu
            p.lam_u, p.lam_q = np.maximum(p.lam_u, floor / p.s_u), np.maximum(p.lam_q, floor / p.s_q)
        if mu <= self.options.screen_mu:
            self.screen_out(p, c_q)
        self.delta = self.delta_last = 0.0
        at_mu = 0  # iterations at the current barrier weight
        filter_ = _Filter()
        status, converged, iterations = "max_iter", False, 0
        mu_final = self.options.tol / 10
        rk4_jacobian = False  # set when a step with the midpoint Jacobian finds no acceptable trial
        restarts = 0
        while True:
            if self.admit(p, mu):  # the screened margins found near at p, by the line search or here
                filter_.reset()
            lin = self.linearise(p, rk4_jacobian=rk4_jacobian or mu <= mu_final)
            error, barrier_error = self.kkt_errors(p, lin, mu)
            if error <= self.options.tol:
                if self.unscreen(p, mu):
                    status, converged = "converged", True
                    break
                self.counts["screen_failures"] += 1  # a screened margin's bound failed: go on with all margins
                filter_.reset()
                continue
            while mu > mu_final and barrier_error <= 10 * mu:  # Fiacco-McCormick
                at_mu = 0
                mu = max(mu_final, min(self.options.mu_factor * mu, mu**self.options.mu_superlinear))
                self.counts["mu_updates"] += 1
                filter_.reset()
                if mu <= self.options.screen_mu:
                    self.screen_out(p, lin["c_q"], lin)
                _, barrier_error = self.kkt_errors(p, lin, mu)
            if iterations >= self.options.max_iter:
                break
            margin_curvature = self.margin_curvature(p, lin)
            step = self.regularised_step(p, lin, mu, self.condense(p, lin, mu, margin_curvature))
            failure = "regularisation_limit" if step is None else None
            if step is not None:
                tau = max(0.99, 1 - mu)
                alpha_max = min(_fraction_to_boundary(p.s_u, step["ds_u"], tau),
                                _fraction_to_boundary(p.s_q, step["ds_q"], tau))
                found = self.line_search(p, lin, step, mu, alpha_max, filter_)
                if found is None and not lin["rk4_jacobian"]:
                    # Near a barrier problem's solution the inexact step need not reduce the
                    # infeasibility: from here on the Newton system takes RK4's Jacobian.
                    rk4_jacobian = True
                    self.counts["midpoint_line_search_failures"] += 1
                    continue  # the same iteration again
                iterations += 1
                at_mu += 1
                if self.hessian != self.options.hessian:
                    self.counts["exact_iterations"] += 1
                elif self.hessian == "midpoint" and at_mu == self.options.exact_after:
                    self.hessian = "exact"  # a crawl: the midpoint curvature may be too coarse here
                if found is None:
                    rescue = self.feasibility_step(p, lin, mu, margin_curvature, tau)
                    if rescue is not None:
                        *found, step = rescue
                        filter_.reset()
                if self.options.verbose:
                    print(f"ip {iterations:4d}  f {self.functions.cost(p.xs, p.us):.6e}  "
                          f"stat {self.errors['stationarity']:.1e}  pr {self.errors['primal']:.1e}  "
                          f"mu {mu:.1e}  delta {self.delta:.0e}  "
                          f"alpha {found[0] if found else 0:.2e} / {alpha_max:.2e}")
                failure = "line_search_failed" if found is None else None
            if failure is not None:  # restart the barrier from mu >= restart_mu while restarts are left
                if restarts < self.options.restarts:
                    restarts, mu, rk4_jacobian = restarts + 1, self.restart(p, lin, mu, filter_), False
                    at_mu = 0
                    continue
                status = failure
                break
            alpha, (p.xs, p.us, p.s_u, p.s_q) = found
            alpha_dual = min(_fraction_to_boundary(p.lam_u, step["dlam_u"], tau),
                             _fraction_to_boundary(p.lam_q, step["dlam_q"], tau))
            kappa = 1e10  # Ipopt's safeguard: each multiplier within [1/kappa, kappa] of mu / s
            p.lam_u = np.clip(p.lam_u + alpha_dual * step["dlam_u"], mu / (kappa * p.s_u), kappa * mu / p.s_u)
            p.lam_q = np.clip(p.lam_q + alpha_dual * step["dlam_q"], mu / (kappa * p.s_q), kappa * mu / p.s_q)
            p.nu_dyn = p.nu_dyn + alpha * (step["nu_qp"] - p.nu_dyn)
            if self.nc:
                p.lam_q[:, self.n_bounds:][~self.screen.working] = 0.0
        self.unscreen(p, mu)
        return p, status, converged, iterations, {**self.errors, "mu": mu}


class _Filter:
    """Ipopt's filter (Wachter and Biegler 2006), without second-order corrections: pairs (theta, phi)."""

    def __init__(self) -> None:
        self.entries: list[tuple[float, float]] = []
        self.theta_max = self.theta_min = None

    def reset(self) -> None:
        """Forget the entries (a new barrier problem); the infeasibility bounds stay, as in Ipopt."""
        self.entries = []

    def bounds(self, theta: float) -> None:
        """Set the infeasibility bounds from the first point of the barrier problem."""
        if self.theta_max is None:
            self.theta_max, self.theta_min = 1e4 * max(1.0, theta), 1e-4 * max(1.0, theta)

    def _verdict(self, theta: float, phi: float, theta_t: float, phi_t: float, alpha: float,
                 slope: float) -> tuple[bool, bool]:
        """Whether the trial is acceptable, and whether accepting it augments the filter.

        Acceptance can only be lost as theta_t grows (``line_search`` relies on it).
        """
        if not (np.isfinite(phi_t) and theta_t <= self.theta_max) or any(
                theta_t >= th and phi_t >= ph for th, ph in self.entries):
            return False, False
        switching = slope < 0 and alpha * (-slope) ** 2.3 > theta**1.1
        armijo = phi_t <= phi + 1e-8 * alpha * slope
        if switching and theta <= self.theta_min:
            return armijo, False
        if not (theta_t <= (1 - 1e-5) * theta or phi_t <= phi - 1e-8 * theta):
            return False, False
        return True, not (switching and armijo)

    def acceptable(self, theta: float, phi: float, theta_t: float, phi_t: float, alpha: float, slope: float) -> bool:
        """Whether the trial (theta_t, phi_t) at step alpha would be accepted from (theta, phi)."""
        return self._verdict(theta, phi, theta_t, phi_t, alpha, slope)[0]

    def accepts(self, theta: float, phi: float, theta_t: float, phi_t: float, alpha: float, slope: float) -> bool:
        """Whether the trial (theta_t, phi_t) at step alpha is acceptable from (theta, phi); augments the filter."""
        accepted, augment = self._verdict(theta, phi, theta_t, phi_t, alpha, slope)
        if augment:
            self.entries.append(((1 - 1e-5) * theta, phi - 1e-8 * theta))
        return accepted


def _fraction_to_boundary(v: np.ndarray, dv: np.ndarray, tau: float) -> float:
    """The largest step in (0, 1] that keeps ``v + alpha dv >= (1 - tau) v`` (v > 0)."""
    shrinking = dv < 0
    if not np.any(shrinking):
        return 1.0
    return float(min(1.0, np.min(-tau * v[shrinking] / dv[shrinking])))


_SOLVERS: dict[tuple, _InteriorPoint] = {}


def _solver(problem: Problem, options: InteriorPointOptions, compiled: bool) -> _InteriorPoint:
    """The solver of a problem's structure and options, built once per process (x0 comes with each run)."""
    key = (problem.structure_fingerprint(), compiled, options.hessian, options.threads,
           options.cost_scale)  # what the evaluations depend on
    if key not in _SOLVERS:
        _SOLVERS[key] = _InteriorPoint(problem, ocp_functions(problem, compiled), options, compiled)
    solver = _SOLVERS[key]
    solver.options = options
    solver.hessian = options.hessian
    solver.timers = dict.fromkeys(solver.timers, 0.0)
    solver.counts = dict.fromkeys(solver.counts, 0)
    return solver


def solve_interior_point(
    problem: Problem,
    options: InteriorPointOptions = InteriorPointOptions(),
    guess: tuple[np.ndarray, np.ndarray] | None = None,
    duals: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    compiled: bool = True,
    box_start: BoxStart | None = None,
) -> Solution:
    """Solve a falling-cat problem by the Riccati interior-point method.

    Args:
        problem: the problem (its x0 is the drop).
        options: Hessian, tolerance, barrier, start and iteration settings.
        guess: states (N+1, 10) [rad, rad/s] and pair torques (N, 4) [N m] to start
            from (a previous solution, a network's prediction), at barrier weight
            ``mu_warm``; from scratch when None, as ``options.start`` says (the
            iterations and time of a first solve in the collision-free box are counted
            in the result's). The guess's first state is replaced by x0, and its nodes in
            deep self-collision are moved toward x0 (``options.repair_depth``).
        duals: ``Solution.duals`` of an earlier interior-point solve (a neighbouring
            drop's): the multipliers of the gaps (N, 10), of the torque bounds (N, 8) and
            of the state bounds and margins (N, 8 + nc; with joint speed bounds, which bound
            the joint rates as the joint bounds do the angles, N, 16 + nc), all but the first positive; raised
            to ``options.dual_floor`` times the start's barrier weight over their slacks where
            below (``mu_warm`` with a guess; without one, that of the stage they start:
            ``mu_box_start`` after the collision-free box, ``mu_init`` from rest), used also
            when nodes of the guess are repaired.
            Measured from the drop 5 deg closer to level (its states shifted by the
            change of x0, 2026-12-18): 22 / 43 iterations at +-90 deg against 28 / 51
            without; over 13 drops (-90 to 90 deg every 15 deg) 421 against 469.
        compiled: compile the stage functions and the sweeps to C (cached on disk).
        box_start: the first stage of the cold start (``collision_free_box_start`` with these
            options), when already solved: the solve starts from it instead of solving it
            again (the same iterates and result, its iterations and time counted in). Only
            without a guess and with ``options.start`` ``"collision_free_box"``
            (``check_box_start``).

    Returns:
        The ``Solution`` (``solver="ip"``, ``duals`` its multipliers); ``converged``
        is True only when the KKT error met ``tol``. ``stats`` holds the final KKT errors, the barrier
        weight, the time per part [s] (``timings_s``: ``dynamics``, ``margins``, ``riccati``,
        ``line_search``) and counters of the last stage (``exact_iterations``: iterations after an
        ``exact_after`` switch), and
        ``start``, the first stage's, when the cold start solved the collision-free box first;
        ``repaired_nodes``, how many of a guess's nodes were repaired; ``margin_evaluations``
        (node, pair) margins evaluated, ``admitted_margins`` screened ones that joined again,
        ``screen_failures`` times a screened margin was found negative before convergence.

    Raises:
        SolverError: the guess, the duals or the box start have the wrong shape or values,
            or x0 violates the self-collision constraint; arguments of other types.
    """
    check_type("problem", problem, Problem)
    check_type("options", options, InteriorPointOptions)
    check_flags(compiled=compiled)
    N, nx, nu = problem.N, problem.nx, problem.nu
    functions = ocp_functions(problem, compiled)
    stats: dict = {"options": dataclasses.asdict(options), "hessian": options.hessian}
    iterations, solve_time, mu = 0, 0.0, options.mu_warm
    if guess is not None:
        (xs, us), count, solve_time = repaired_guess(problem, guess, options.repair_depth, compiled)
        if options.repair_depth is not None:
            stats["repaired_nodes"] = count
    if duals is not None:
        state_bounds = 2 * problem.state_bounds()[1].size  # a lower and an upper bound each
        shapes = {"gaps": (N, nx), "torque bounds": (N, 2 * nu),
                  "state bounds and margins": (N, state_bounds + functions.nc)}
        duals = checked_duals(duals, shapes, "the interior point", positive=list(shapes)[1:])
    check_clear_start(problem, functions)
    check_box_start(problem, box_start, guess, options)
    if guess is None:
        xs, us = (np.array(a, dtype=float) for a in problem.cold_start_guess())
        mu = options.mu_init
        if options.start == "collision_free_box" and box_start is None:
            box_start = collision_free_box_start(problem, options, compiled)
        if box_start is not None:
            xs, us, mu = box_start.xs, box_start.us, options.mu_box_start
            iterations, solve_time = box_start.iterations, box_start.solve_time
            stats["start"] = box_start.stats
    p, outcome, details = _run(problem, options, compiled, xs, us, mu, duals)
    stats.update(details)
    return evaluate(problem, p.xs, p.us, functions, cost=outcome["cost"], status=outcome["status"],
                    converged=outcome["converged"], iterations=iterations + outcome["iterations"],
                    solve_time=solve_time + outcome["solve_time_s"], solver="ip", stats=stats,
                    duals=(p.nu_dyn, p.lam_u, p.lam_q))


def collision_free_box_start(problem: Problem, options: InteriorPointOptions = InteriorPointOptions(),
                             compiled: bool = True) -> BoxStart | None:
    """The first stage of the interior point's default cold start: the drop in the collision-free box.

    ``Problem.in_collision_free_box`` solved from rest (``Problem.cold_start_guess``) at
    ``mu_init`` to ``box_start_tol``; its iterate is only a start, not evaluated as a
    ``Solution``. None when the problem has no such box (no self-collision constraint, or
    x0 outside the box).
    """
    inner = problem.in_collision_free_box()
    if inner is None:
        return None
    xs, us = (np.array(a, dtype=float) for a in inner.cold_start_guess())
    box, outcome, details = _run(inner, dataclasses.replace(options, tol=options.box_start_tol), compiled,
                                 xs, us, options.mu_init)
    return BoxStart(box.xs, box.us, outcome["status"], outcome["converged"], outcome["iterations"],
                    outcome["solve_time_s"], outcome["cost"], box_start_key(problem, options), details)


def _run(problem: Problem, options: InteriorPointOptions, compiled: bool, xs: np.ndarray, us: np.ndarray,
         mu: float, duals: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> tuple[_Point, dict, dict]:
    """Iterate on a problem from states xs [rad, rad/s] and torques us [N m] (x_0 set to x0) at barrier weight mu.

    Returns:
        The last iterate; its outcome (``status``, ``converged``, ``iterations``,
        ``solve_time_s`` [s], ``cost``); the details for ``stats`` (final KKT errors and
        barrier weight, ``timings_s``, counters).
    """
    solver = _solver(problem, options, compiled)
    xs = xs.copy()
    xs[0] = problem.x0
    start = time.perf_counter()
    p, status, converged, count, errors = solver.run(xs, us, mu, duals)
    outcome = {"status": status, "converged": converged, "iterations": count,
               "solve_time_s": time.perf_counter() - start, "cost": solver.functions.cost(p.xs, p.us)}
    details = {**errors, "timings_s": {name: float(value) for name, value in solver.timers.items()},
               **{name: int(value) for name, value in solver.counts.items()}}
    return p, outcome, details
