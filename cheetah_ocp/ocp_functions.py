"""The stage functions every optimiser shares: RK4 step, cost, self-collision margins, derivatives.

Built once per problem structure from ``dynamics.falling_cat_dynamics``, the problem's
weights and its self-collision clearance, as SX Functions of one stage, optionally
compiled to C (``codegen``). Solvers evaluate them for all stages at once with ``map``
(``horizon_map``): Ipopt/FATROP through an MX graph of one stage, the interior point and
DDP numerically. Compiled, they are loaded from the records of ``codegen.compiled_parts``
when there are some, and the symbolic graphs (``dynamics``, ``step_graph``,
``collision_graph``) are built only when asked for.
"""

from __future__ import annotations

import json
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import casadi as ca
import numpy as np

from cheetah_ocp.codegen import Groups, made_parts
from cheetah_ocp.collision_constraints import CollisionConstraints
from cheetah_ocp.dynamics import RK4_TABLEAU, FallingCatDynamics, explicit_rk_derivatives, falling_cat_dynamics, rk4
from cheetah_ocp.exceptions import SolverError
from cheetah_ocp.problem import Problem

T = TypeVar("T")


@dataclass(frozen=True, eq=False)
class OcpFunctions:
    """Stage functions of a problem, with ``z = [x; u]`` (nx + nu = 14).

    Attributes:
        dynamics: the continuous dynamics they were built from (built when first asked for).
        step: ``(x, u) -> x_next``, one RK4 step of the problem's dt.
        step_graph: the same step as a differentiable MX graph of four calls of f
            (never compiled; built when first asked for), for solvers that differentiate
            the NLP themselves.
        step_jac: ``(x, u) -> (x_next, dF/dz)``, dF/dz of shape (nx, nz).
        step_hess: ``(x, u, lam) -> h``, the upper triangle (column-major) of the
            Hessian of ``lam' F(x, u)`` w.r.t. z, as nz (nz + 1) / 2 numbers.
        running: ``(x, u) -> dt * (|x - x_des|^2_Q + |u|^2_R)``.
        terminal: ``x -> |x - x_des|^2_Qf``.
        running_hess: constant Hessian of ``running`` w.r.t. z, (nz, nz).
        terminal_hess: constant Hessian of ``terminal``, (nx, nx).
        x_des: the desired state (nx,).
        built_for: ``Problem.stage_fingerprint`` of the problems they serve.
        collision: ``joints (4) -> margins (nc)``, the self-collision lower bounds less
            the clearance [m], to keep >= 0; None when the problem has no such constraint.
        collision_graph: the same margins, never compiled (differentiable by CasADi; built
            when first asked for).
        collision_jac: ``joints -> (margins, d margins / d joints (nc, 4))``.
        collision_hess: ``(joints, mu) -> h``, upper triangle (column-major) of the
            Hessian of ``mu' margins`` w.r.t. the joints, 10 numbers.
        collision_hessians: ``joints -> (10, nc)``, the same upper triangle of each
            margin's Hessian (a column per margin).
        collision_pairs: the pairs of bodies behind the margins.
        pair_margins: for each pair j, ``joints -> margin j`` [m] alone (the pair's own
            terms: 8-26 % of ``collision``'s instructions), for solvers that evaluate
            only the pairs near contact.
        pair_margin_jacs: for each pair j, ``joints -> (margin j, d margin j / d joints (1, 4))``.
    """

    step: ca.Function
    step_jac: ca.Function
    step_hess: ca.Function
    running: ca.Function
    terminal: ca.Function
    running_hess: np.ndarray
    terminal_hess: np.ndarray
    x_des: np.ndarray
    built_for: str
    #: name -> the symbolic graph (``dynamics``, ``step_graph``, ``collision_graph``), built once
    graphs: Callable[[str], Any] = field(repr=False)
    collision: ca.Function | None = None
    collision_jac: ca.Function | None = None
    collision_hess: ca.Function | None = None
    collision_hessians: ca.Function | None = None
    collision_pairs: tuple[tuple[str, str], ...] = ()
    pair_margins: tuple[ca.Function, ...] = ()
    pair_margin_jacs: tuple[ca.Function, ...] = ()

    @property
    def dynamics(self) -> FallingCatDynamics:
        """The continuous dynamics the stage functions were built from."""
        return self.graphs("dynamics")

    @property
    def step_graph(self) -> ca.Function:
        """The RK4 step as an MX graph of four calls of f (never compiled)."""
        return self.graphs("step_graph")

    @property
    def collision_graph(self) -> ca.Function | None:
        """The self-collision margins as an SX Function never compiled; None without them."""
        return self.graphs("collision_graph") if self.collision is not None else None

    @property
    def nx(self) -> int:
        """State dimension."""
        return self.step.size1_in(0)

    @property
    def nu(self) -> int:
        """Input dimension."""
        return self.step.size1_in(1)

    @property
    def nc(self) -> int:
        """Number of self-collision constraints per node (0 without them)."""
        return 0 if self.collision is None else self.collision.size1_out(0)

    def running_grad(self, xs: np.ndarray, us: np.ndarray) -> np.ndarray:
        """Gradients of the running cost at each stage, (N, nz), for states (N, nx), inputs (N, nu)."""
        return np.hstack([xs - self.x_des, us]) @ self.running_hess

    def cost(self, xs: np.ndarray, us: np.ndarray) -> float:
        """The task cost of states (N+1, nx) and inputs (N, nu): running plus terminal."""
        z = np.hstack([xs[:-1] - self.x_des, us])
        dx = xs[-1] - self.x_des
        return float(0.5 * np.sum((z @ self.running_hess) * z) + 0.5 * dx @ self.terminal_hess @ dx)

    def terminal_grad(self, x: np.ndarray) -> np.ndarray:
        """Gradient of the terminal cost, (nx,)."""
        return self.terminal_hess @ (x - self.x_des)


def check_functions(problem: Problem, functions: OcpFunctions) -> None:
    """Refuse stage functions built for another problem's dynamics, weights, desired state or clearance.

    Raises:
        SolverError: ``functions.built_for`` is not ``problem.stage_fingerprint()``.
    """
    if functions.built_for != problem.stage_fingerprint():
        raise SolverError("functions were built for another problem (its model, dt, weights, desired state "
                          "or self-collision clearance differ): ocp_functions(problem) builds this one's")


def horizon_map(function: ca.Function, n: int, threads: int) -> ca.Function:
    """``function`` mapped over n stages, over ``threads`` threads when more than one."""
    return function.map(n, "thread", threads) if threads > 1 else function.map(n)


def upper_triangle(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the upper triangle of an n x n matrix, column by column.

    The order in which ``step_hess`` and ``collision_hess`` return their entries.
    """
    rows, cols = np.triu_indices(n)
    order = np.lexsort((rows, cols))
    return rows[order], cols[order]


def block_entries(n: int, block: slice) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where a diagonal block's upper triangle lies in ``upper_triangle(n)``.

    Returns:
        The indices of its entries in ``upper_triangle(n)``'s order, and their rows and
        columns within the block, so that ``upper[:, entries] += M[:, rows, cols]`` adds
        the block matrices M to stage-wise upper triangles.
    """
    rows, cols = upper_triangle(n)
    inside = (rows >= block.start) & (cols < block.stop)  # rows <= cols: both in the block
    return np.flatnonzero(inside), rows[inside] - block.start, cols[inside] - block.start


def upper_entries(matrix: ca.SX | ca.MX, n: int) -> ca.SX | ca.MX:
    """The entries of ``matrix``'s upper triangle in the order of ``upper_triangle(n)``."""
    return ca.vertcat(*[matrix[: j + 1, j] for j in range(n)])


def build_ocp_functions(problem: Problem, compiled: bool = True) -> OcpFunctions:
    """Build (and compile, unless told not to) the stage functions of a problem.

    The dynamics' and the self-collision margins' functions are made once per process
    and dynamics (``Problem.dynamics_fingerprint``: model and dt) or model and clearance
    (``Problem.model_fingerprint``; the margins are built from the URDF): problems that differ in their joint box,
    weights or horizon share them (a cold start solves two such problems). Compiled, they are
    loaded from their records in the cache without building them
    (``codegen.compiled_parts``), or built, and their libraries compiled side by side.

    Args:
        problem: its model, dt, weights, x_des and self-collision clearance are used; x0
            is not.
        compiled: generate C and compile it (cached on disk) for speed.

    Returns:
        The ``OcpFunctions``.
    """
    nx, nu = problem.nx, problem.nu
    clearance = problem.limits.self_collision_clearance
    steps_key = ("steps", problem.dynamics_fingerprint(), compiled)
    collision_key = ("collision", problem.model_fingerprint(), clearance, compiled)
    parts = {steps_key: _StepPart(problem)}
    if clearance is not None:
        parts[collision_key] = _CollisionPart(problem)
    _make_parts(parts, compiled)
    step, step_jac, step_hess = _PARTS[steps_key]
    collision = _PARTS.get(collision_key, {})

    def graphs(name: str) -> Any:
        part = parts[collision_key] if name == "collision_graph" else parts[steps_key]
        return part.graphs()[name]

    x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
    dx = x - ca.DM(problem.x_des)
    w = problem.weights
    running = ca.Function("running_cost", [x, u], [
        problem.dt * (ca.dot(ca.DM(w.Q) * dx, dx) + ca.dot(ca.DM(w.R) * u, u))])
    terminal = ca.Function("terminal_cost", [x], [ca.dot(ca.DM(w.Qf) * dx, dx)])
    return OcpFunctions(
        step=step,
        step_jac=step_jac,
        step_hess=step_hess,
        running=running,
        terminal=terminal,
        running_hess=np.diag(2.0 * problem.dt * np.concatenate([w.Q, w.R])),
        terminal_hess=np.diag(2.0 * w.Qf),
        x_des=np.asarray(problem.x_des),
        built_for=problem.stage_fingerprint(),
        graphs=graphs,
        **collision,
    )


class _Part(ABC):
    """A part of the stage functions: its spec, its symbolic graphs (built once per process), how to assemble it."""

    def __init__(self, problem: Problem, spec: dict) -> None:
        self.problem, self.spec = problem, spec

    def graphs(self) -> dict:
        """The part's symbolic Functions and graphs (``_build``), once per process and spec."""
        return _shared(("graphs", json.dumps(self.spec, sort_keys=True)), self._build)

    @abstractmethod
    def _build(self) -> dict:
        """The symbolic Functions and graphs."""

    @abstractmethod
    def groups(self) -> tuple[Groups, dict]:
        """The libraries to compile (Functions, name prefix) and the notes to record with them."""

    @abstractmethod
    def assemble(self, made: list[list[ca.Function]], notes: dict) -> object:
        """The part from its groups' Functions (compiled or not) and notes."""


def _make_parts(parts: dict[tuple, _Part], compiled: bool) -> None:
    """Make the parts not made yet in this process, compiled or built.

    Compiled parts are loaded from their records, or built and compiled together
    (concurrently; ``codegen.compiled_parts``).
    """
    pending = {key: part for key, part in parts.items() if key not in _PARTS}
    made = made_parts([(part.spec, part.groups) for part in pending.values()], compiled)
    for (key, part), (functions, notes) in zip(pending.items(), made, strict=True):
        _PARTS[key] = part.assemble(functions, notes)


class _StepPart(_Part):
    """The dynamics of the problem's model, and its RK4 step of dt with the step's derivatives."""

    def __init__(self, problem: Problem) -> None:
        super().__init__(problem, {"part": "steps", "dynamics": problem.dynamics_fingerprint()})

    def _build(self) -> dict:
        problem = self.problem
        dynamics = falling_cat_dynamics(problem.model)
        # An MX graph of four calls of f, for symbolic use (the shooting NLP's constraints).
        xm, um = ca.MX.sym("x", problem.nx), ca.MX.sym("u", problem.nu)
        step_graph = ca.Function("cat_step_graph", [xm, um], [rk4(dynamics.f, xm, um, problem.dt)],
                                 ["x", "u"], ["x_next"])
        return {"dynamics": dynamics, "step_graph": step_graph}

    def groups(self) -> tuple[Groups, dict]:
        problem, dynamics = self.problem, self.graphs()["dynamics"]
        nx, nu = problem.nx, problem.nu
        x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        step = ca.Function("cat_step", [x, u], [dynamics.step(x, u, problem.dt)], ["x", "u"], ["x_next"])
        # The derivatives by the chain rule through RK4's four stages (``explicit_rk_derivatives``):
        # 59k instructions for the Hessian, 3.3 times faster compiled than CasADi's Hessian of the
        # MX graph of four calls of f used before.
        lam = ca.SX.sym("lam", nx)
        x_next, jac, hess = explicit_rk_derivatives(dynamics.f, x, u, lam, problem.dt, RK4_TABLEAU)
        step_jac = ca.Function("cat_step_jac", [x, u], [x_next, jac], ["x", "u"], ["x_next", "jac"], {"cse": True})
        step_hess = ca.Function("cat_step_hess", [x, u, lam], [upper_entries(hess, nx + nu)], ["x", "u", "lam"],
                                ["hess_upper"], {"cse": True})
        return [([step, step_jac, step_hess], "cheetah_ocp_stage")], {}

    def assemble(self, made: list[list[ca.Function]], notes: dict) -> object:
        return tuple(made[0])


_PARTS: dict[tuple, object] = {}


def _shared(key: tuple, build: Callable[[], T]) -> T:
    """``build()``, once per process and key."""
    if key not in _PARTS:
        _PARTS[key] = build()
    return _PARTS[key]


def ocp_functions(problem: Problem, compiled: bool = True) -> OcpFunctions:
    """``build_ocp_functions``, once per process and problem structure (``Problem.structure_fingerprint``).

    Problems that differ only in x0 share one. Compiled and recorded on disk
    (``codegen.compiled_parts``), the default problem's load in 0.01 s; built, they took
    5.4 s although their libraries were cached (the C code is generated and hashed; 2026-12-22).
    """
    key = ("ocp", problem.structure_fingerprint(), compiled)
    return _shared(key, lambda: build_ocp_functions(problem, compiled=compiled))


class _CollisionPart(_Part):
    """The self-collision margins of the problem's clearance and their derivatives.

    Compiled into libraries of their own, so that the dynamics library is shared by
    problems with and without the constraint.
    """

    def __init__(self, problem: Problem) -> None:
        super().__init__(problem, {"part": "collision", "model": problem.model_fingerprint(),
                                   "clearance": float(problem.limits.self_collision_clearance)})

    def _build(self) -> dict:
        problem = self.problem
        clearance = problem.limits.self_collision_clearance
        bounds = CollisionConstraints(problem.model.urdf, clearance=clearance)
        joints = ca.SX.sym("joints", problem.nu)
        margin = bounds.distance(joints) - clearance
        return {"collision_graph": ca.Function("collision", [joints], [margin], ["joints"], ["margin"]),
                "joints": joints, "margin": margin, "body_pairs": [list(pair) for pair in bounds.pairs]}

    def groups(self) -> tuple[Groups, dict]:
        graphs = self.graphs()
        joints, margin, nu = graphs["joints"], graphs["margin"], self.problem.nu
        mu = ca.SX.sym("mu", margin.numel())
        jac = ca.densify(ca.jacobian(margin, joints))
        # Ipopt's weighted Hessian as the Jacobian of the (forward-mode) Jacobian, common
        # subexpressions merged: 67k instructions against 99k for CasADi's forward-over-reverse
        # Hessian, and 21 against 27 ms compiled for 501 nodes (2026-12-17); the same values to
        # rounding. The IP's per-margin Hessians stay CasADi's (docs/solver_history.md, "Eighth session":
        # in this form a guess of experiments/guess_study.py failed); the IP evaluates few of them.
        hess = ca.densify(ca.jacobian(ca.mtimes(jac.T, mu), joints))
        functions = [
            graphs["collision_graph"],
            ca.Function("collision_jac", [joints], [margin, jac], ["joints"], ["margin", "jac"]),
            ca.Function("collision_hess", [joints, mu], [upper_entries(hess, nu)],
                        ["joints", "mu"], ["hess_upper"], {"cse": True}),
            ca.Function("collision_hessians", [joints],
                        [ca.horzcat(*[upper_entries(ca.densify(ca.hessian(margin[i], joints)[0]), nu)
                                      for i in range(margin.numel())])], ["joints"], ["hess_upper"]),
        ]
        # Each pair's margin on its own (CasADi keeps only the expressions it depends on); a library of
        # their own, so that the one above stays cached.
        pairs = [ca.Function(f"collision_pair_{j}", [joints], [margin[j]], ["joints"], ["margin"])
                 for j in range(margin.numel())]
        pairs += [ca.Function(f"collision_pair_jac_{j}", [joints], [margin[j], jac[j, :]], ["joints"],
                              ["margin", "jac"]) for j in range(margin.numel())]
        # three libraries of about 113k, 99k and 47k instructions, so that they compile side by side
        return ([(functions[:3], "cheetah_ocp_collision"), (functions[3:], "cheetah_ocp_collision_hessians"),
                 (pairs, "cheetah_ocp_collision_pairs")], {"body_pairs": graphs["body_pairs"]})

    def assemble(self, made: list[list[ca.Function]], notes: dict) -> object:
        (margins, jacobian, weighted), (each,), pairs = made
        nc = len(pairs) // 2
        return {"collision": margins, "collision_jac": jacobian, "collision_hess": weighted,
                "collision_hessians": each,
                "collision_pairs": tuple(tuple(pair) for pair in notes["body_pairs"]),
                "pair_margins": tuple(pairs[:nc]), "pair_margin_jacs": tuple(pairs[nc:])}
