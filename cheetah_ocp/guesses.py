"""A guess for the solvers (states and pair torques to start from): its checks and its repair.

A guess can be a neighbouring drop's optimum, a network's prediction, a rollout or a
combination of trajectories. Its nodes where links overlap deeply are a trap for a
Newton method: inside overlapping shapes the self-collision bounds' gradients do not
lead out (``collision_constraints``): a method without a restoration phase (the
Riccati interior point) fails there in its line search, and Ipopt, measured, takes
several times more iterations or stops at its cap. ``repaired`` moves such nodes
toward a state known to be collision-free: x0 (the drop's pose, which the solvers
refuse in collision) or a solution's.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from collections.abc import Collection
from dataclasses import dataclass
from typing import Literal

import numpy as np

from cheetah_ocp.checks import check_choice, checked_array, is_real
from cheetah_ocp.exceptions import GuessError, SolverError
from cheetah_ocp.ocp_functions import OcpFunctions, ocp_functions
from cheetah_ocp.problem import JOINT_ANGLES, Problem
from cheetah_ocp.trajectory import Solution

Guess = tuple[np.ndarray, np.ndarray]
#: How a solve without a guess starts when the problem has the self-collision constraint:
#: from the optimum of ``Problem.in_collision_free_box``, or from ``Problem.cold_start_guess``.
Start = Literal["collision_free_box", "rest"]

#: How far the solvers move a guess's node in deep self-collision toward x0: until its
#: margins are at least this [m] (``repaired``'s ``to_margin``). Measured with the interior
#: point on the 20 guesses of ``experiments/guess_study.py`` that have nodes below -2 cm
#: (``--repairs none 0.02:0.01 0.02:0.005 0.02:0 0.02:x0``, both families): 0.01 and 0.005
#: converged from all 20, within 1.7 of the optimum's cost; 0 from 19; all the way to x0
#: from 19, four of them at optima 3.5-9 % above (1363.64 against 1301.84 at -90 deg;
#: 1609.95, 1615.15 and 1693.28 against 1555.64 at +90); as they were, from 13. The
#: check costs about 4 ms (501 nodes), a repair of 200 nodes about 40 ms.
REPAIR_MARGIN = 0.01


@dataclass(frozen=True)
class BoxStart:
    """The first stage of a solver's cold start: the optimum of ``Problem.in_collision_free_box``.

    Attributes:
        xs: its states (N+1, 10) [rad, rad/s], x0 the first.
        us: its pair torques (N, 4) [N m].
        status: the solver's status on the box problem.
        converged: whether the solver met its tolerance there.
        iterations: the solver's iterations.
        solve_time: the solver's wall time [s].
        cost: the cost of (xs, us).
        solved_for: ``box_start_key`` of the drop and options it was solved for: the solvers
            take it only for that drop and those options.
        details: the interior point's final KKT errors and barrier weight, time per part
            [s] (``timings_s``) and counters, or None.
    """

    xs: np.ndarray
    us: np.ndarray
    status: str
    converged: bool
    iterations: int
    solve_time: float
    cost: float
    solved_for: str
    details: dict | None = None

    @property
    def final_pitch(self) -> float:
        """The pitch at the last node [rad]."""
        return float(self.xs[-1, 0])

    @property
    def stats(self) -> dict:
        """As a solution's ``stats["start"]`` holds it (times in s)."""
        stats = {"box": "collision_free", "status": self.status, "converged": self.converged,
                 "iterations": self.iterations, "solve_time_s": self.solve_time, "cost": self.cost}
        return stats if self.details is None else {**stats, **self.details}


def box_start_key(problem: Problem, options: object) -> str:
    """What a ``BoxStart`` of a drop is solved for: the problem (with its model's numbers and x0), the options.

    A digest of ``Problem.structure_fingerprint``, x0, the options' type (the solver) and
    every option, as ``BoxStart.solved_for`` holds it.
    """
    spec = {"problem": problem.structure_fingerprint(), "x0": np.asarray(problem.x0, dtype=float).tolist(),
            "solver": type(options).__name__, "options": dataclasses.asdict(options)}
    return hashlib.sha256(json.dumps(spec, sort_keys=True, default=repr).encode()).hexdigest()[:16]


def check_box_start(problem: Problem, box_start: BoxStart | None, guess: Guess | None, options: object) -> None:
    """Refuse a solver's ``box_start`` where the solve would not start from it, or of another drop (a SolverError).

    It starts only a solve without a guess whose option ``start`` is ``"collision_free_box"``,
    and it must be of the problem: its shapes the horizon's, its first state x0 (within 1e-6),
    and solved for this problem with these options (``box_start_key``): the result counts its
    iterations and time, and reports it as its first stage.
    """
    if box_start is None:
        return
    if not isinstance(box_start, BoxStart):
        raise SolverError(f"box_start must be a BoxStart (solvers.collision_free_box_start), got "
                          f"{type(box_start).__name__}")
    if guess is not None or options.start != "collision_free_box":
        raise SolverError("box_start starts only a cold start with start='collision_free_box' (no guess)")
    xs, _ = checked_guess(problem, (box_start.xs, box_start.us))
    if not np.allclose(xs[0], problem.x0, rtol=0.0, atol=1e-6):  # Ipopt's x0 is a constraint, met to its tolerance
        raise SolverError("box_start is of another drop: its first state is not the problem's x0")
    if box_start.solved_for != box_start_key(problem, options):
        raise SolverError("box_start was solved for another problem, solver or options "
                          "(collision_free_box_start with this problem and these options gives one)")


#: Largest magnitude of a guess's values (angles [rad], rates [rad/s], torques [N m]): past it
#: a guess is no motion of this robot (its optimal rates stay below 100 rad/s, its torques
#: below 52 N m), and its numbers would overflow the solvers' arithmetic.
GUESS_LIMIT = 1e4


def checked_guess(problem: Problem, guess: Guess) -> Guess:
    """Float copies of a guess's states (N+1, 10) [rad, rad/s] and pair torques (N, 4) [N m].

    Raises:
        GuessError: not two arrays of real numbers, wrong shapes, non-finite values, or
            values above ``GUESS_LIMIT`` in magnitude.
    """
    N, nx, nu = problem.N, problem.nx, problem.nu
    if not isinstance(guess, (tuple, list)) or len(guess) != 2:
        raise GuessError("a guess must be two arrays, the states and the pair torques")
    xs = checked_array("the guess's states", guess[0], (N + 1, nx), GuessError)
    us = checked_array("the guess's torques", guess[1], (N, nu), GuessError)
    largest = max(np.abs(xs).max(), np.abs(us).max())
    if largest > GUESS_LIMIT:
        raise GuessError(f"the guess holds {largest:.3g} in magnitude, above {GUESS_LIMIT:g} (rad, rad/s, N m): "
                         "not a motion of this robot")
    return xs, us


def checked_duals(duals: object, shapes: dict[str, tuple[int, ...]], solver: str,
                  positive: Collection[str] = ()) -> tuple[np.ndarray, ...]:
    """Float copies of a warm start's multipliers (``Solution.duals`` of an earlier solve of ``solver``).

    Args:
        duals: one array per entry of ``shapes``, in its order.
        shapes: each array's name and shape.
        solver: the solver they are of, for the messages (``"Ipopt"``).
        positive: the names of the arrays that must be positive (multipliers of bounds).

    Raises:
        GuessError: not a tuple or list of ``len(shapes)`` arrays; an array not of real numbers,
            of another shape, not finite, or (of ``positive``) not positive.
    """
    listing = ", ".join(f"{name} {shape}" for name, shape in shapes.items())
    if not isinstance(duals, (tuple, list)) or len(duals) != len(shapes):
        got = f"{len(duals)} arrays" if isinstance(duals, (tuple, list)) else type(duals).__name__
        raise GuessError(f"duals must be {len(shapes)} arrays, {listing} ({solver}'s Solution.duals), got {got}")
    arrays = []
    for i, ((name, shape), value) in enumerate(zip(shapes.items(), duals, strict=True)):
        array = checked_array(f"duals[{i}] ({name})", value, shape, GuessError)
        if name in positive and not np.all(array > 0):
            raise GuessError(f"duals[{i}] ({name}) must be positive (multipliers of bounds), "
                             f"got minimum {array.min():.3g}")
        arrays.append(array)
    return tuple(arrays)


def shifted(problem: Problem, other: Solution) -> np.ndarray:
    """Another drop's solution states (N+1, 10) moved by the change of x0 [rad, rad/s].

    The guess the benchmarks, the experiments and the CLI's ``--guess`` take from a
    neighbouring drop's solution (measured better than its states as they are, whose
    first interval then carries the whole change of x0).
    """
    return other.xs + (problem.x0 - other.problem.x0)


def check_start(start: str) -> None:
    """Refuse a solver option ``start`` that is not a ``Start`` (a SolverError)."""
    check_choice("start", start, Start)


def check_clear_start(problem: Problem, functions: OcpFunctions, strict: bool = False,
                      x0: np.ndarray | None = None) -> None:
    """Refuse a drop whose initial joint angles violate the self-collision constraint (a SolverError).

    The constraint's margins (``functions.collision``, [m] beyond the clearance) at x0 (the
    problem's when None) must be >= 0, or > 0 with ``strict`` (a log barrier needs them positive).
    """
    if not functions.nc:
        return
    x0 = problem.x0 if x0 is None else x0
    margin = np.asarray(functions.collision(x0[JOINT_ANGLES])).min()
    if margin < 0 or (strict and margin <= 0):
        raise SolverError("the initial joint angles violate the self-collision constraint "
                          f"(links closer than {problem.limits.self_collision_clearance} m)")


def check_repair_depth(depth: float | None) -> None:
    """Refuse a solver option ``repair_depth`` [m] that is neither None nor a finite number >= 0 (a SolverError)."""
    if depth is not None and not (is_real(depth) and 0 <= depth < np.inf):
        raise SolverError(f"repair_depth must be >= 0 [m] or None, got {depth!r}")


def repaired_guess(problem: Problem, guess: Guess, depth: float | None,
                   compiled: bool = True) -> tuple[Guess, int, float]:
    """A solver's start from a guess: checked, x0 as its first state, its deep collisions repaired.

    The nodes whose margins are below ``-depth`` [m] move toward x0 until they are
    ``REPAIR_MARGIN`` clear (``repaired``); None leaves them as they are.

    Returns:
        The states (N+1, 10) [rad, rad/s] and pair torques (N, 4) [N m], the number of
        repaired nodes, and the time taken [s] (part of the solve's).

    Raises:
        SolverError: as ``checked_guess``.
    """
    start = time.perf_counter()
    xs, us = checked_guess(problem, guess)
    xs[0] = problem.x0
    count = 0
    if depth is not None:
        xs, count = repaired(problem, xs, problem.x0, depth, REPAIR_MARGIN, compiled=compiled)
    return (xs, us), count, time.perf_counter() - start


def repaired(problem: Problem, xs: np.ndarray, toward: np.ndarray, depth: float = 0.0,
             to_margin: float | None = None, box: bool = False, compiled: bool = True) -> tuple[np.ndarray, int]:
    """States whose nodes in deep self-collision are moved toward collision-free ones.

    A node is repaired when one of its self-collision margins (``ocp_functions``: the
    bound on the links' distance less the clearance) is below ``-depth`` [m], or, with
    ``box``, when its joint angles leave the problem's box. Problems without the
    self-collision constraint check only the box. A repaired node takes the state
    ``toward`` gives it, or, with ``to_margin``, moves on the straight line to that
    state only as far as bisection (20 halvings) finds needed: to a point where its
    margins are all at least ``to_margin`` [m] (and, with ``box``, it is inside the box)
    while 2^-20 of the way less is not, or all the way when none is found (the margins
    need not grow monotonically along the line). Every state component moves: moving
    the joint angles alone was measured worse once (two line-search failures of the
    interior point in the 12 ``patterns`` guesses of ``experiments/guess_study.py``).

    Args:
        problem: the drop.
        xs: states (N+1, 10) [rad, rad/s].
        toward: states known to be feasible: (N+1, 10), or one state (10,) for all.
        depth: how far below zero a margin may be [m] (negative: how far above it must be).
        to_margin: how far a repaired node is moved (None: all the way).
        box: repair the nodes outside the joint box too.
        compiled: of the problem's stage functions (shared with the solves).

    Returns:
        The repaired copy of xs, and how many nodes were repaired.
    """
    collision = ocp_functions(problem, compiled).collision
    lim = problem.limits

    def feasible(states: np.ndarray, margin: float) -> np.ndarray:
        joints = states[:, JOINT_ANGLES]
        ok = np.ones(len(states), dtype=bool)
        if box:
            ok &= np.all((joints >= lim.joint_lower) & (joints <= lim.joint_upper), axis=1)
        if collision is not None:
            ok &= np.asarray(collision.map(len(states))(joints.T)).min(axis=0) >= margin
        return ok

    bad = ~feasible(xs, -depth)
    out = xs.copy()
    target = np.broadcast_to(toward, xs.shape)[bad]
    if to_margin is None or not bad.any():
        out[bad] = target
        return out, int(bad.sum())
    start = xs[bad]
    low, high = np.zeros(len(start)), np.ones(len(start))  # high: a fraction known to do (or 1)
    for _ in range(20):
        middle = (low + high) / 2
        ok = feasible(start + middle[:, None] * (target - start), to_margin)
        high, low = np.where(ok, middle, high), np.where(ok, low, middle)
    out[bad] = start + high[:, None] * (target - start)
    return out, int(bad.sum())
