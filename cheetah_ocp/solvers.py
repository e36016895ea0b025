"""One entry to the solvers of the multiple-shooting NLP, chosen by the type of their options.

``ShootingOptions`` solve with Ipopt or FATROP (``shooting``), ``InteriorPointOptions``
with the Riccati interior point (``interior_point``), ``DDPOptions`` by DDP (``ddp``);
the CLI, the multi-start and the benchmarks call this instead of choosing themselves.
Each solver puts its options into the solution's ``stats["options"]`` (and so into a saved
file's meta), whether called here or by itself.
"""

from __future__ import annotations

import numpy as np

from cheetah_ocp import interior_point, shooting
from cheetah_ocp.checks import check_type
from cheetah_ocp.ddp import DDPOptions, solve_ddp
from cheetah_ocp.exceptions import SolverError
from cheetah_ocp.guesses import BoxStart
from cheetah_ocp.interior_point import InteriorPointOptions, solve_interior_point
from cheetah_ocp.problem import Problem
from cheetah_ocp.shooting import ShootingOptions, solve_shooting
from cheetah_ocp.trajectory import Solution

SolverOptions = ShootingOptions | InteriorPointOptions | DDPOptions


def solve(problem: Problem, options: SolverOptions, guess: tuple[np.ndarray, np.ndarray] | None = None,
          duals: tuple[np.ndarray, ...] | None = None, compiled: bool = True,
          box_start: BoxStart | None = None) -> Solution:
    """Solve a drop with the solver the options are of.

    Args:
        problem: the drop.
        options: ``ShootingOptions`` (Ipopt, FATROP), ``InteriorPointOptions`` or ``DDPOptions``.
        guess: states (N+1, 10) [rad, rad/s] and pair torques (N, 4) [N m] to start from;
            the solver's cold start when None.
        duals: ``Solution.duals`` of an earlier solve of the same solver (Ipopt's or the IP's; not FATROP's or DDP's).
        compiled: compile the stage functions (cached on disk).
        box_start: the first stage of the cold start, already solved (``collision_free_box_start``
            with the same options; not for DDP).

    Returns:
        The solver's ``Solution``, its options in ``stats["options"]``.

    Raises:
        SolverError: a problem that is not a ``Problem``, options of another type, a bad guess,
            duals or box start (or duals or a box start for DDP), options the backend refuses.
        SolverFailedError: Ipopt or FATROP raised an error and returned no solution.
    """
    check_type("problem", problem, Problem)
    if isinstance(options, InteriorPointOptions):
        return solve_interior_point(problem, options, guess=guess, duals=duals, compiled=compiled,
                                    box_start=box_start)
    if isinstance(options, DDPOptions):
        if duals is not None or box_start is not None:
            raise SolverError("DDP takes no multipliers (duals) and no box start")
        return solve_ddp(problem, options, guess=guess, compiled=compiled)
    if isinstance(options, ShootingOptions):
        return solve_shooting(problem, options, guess=guess, duals=duals, compiled=compiled, box_start=box_start)
    raise SolverError(f"options must be ShootingOptions, InteriorPointOptions or DDPOptions, "
                      f"got {type(options).__name__}")


def collision_free_box_start(problem: Problem, options: ShootingOptions | InteriorPointOptions,
                             compiled: bool = True) -> BoxStart | None:
    """The first stage of a solver's default cold start, solved: the drop in the collision-free box.

    What ``solve(problem, options)`` solves first when ``options.start`` is
    ``"collision_free_box"``; given back as ``solve(..., box_start=...)`` it starts that
    solve without solving it again. Computed whatever ``options.start`` says. None when the
    problem has no such box (no self-collision constraint, or x0 outside it).

    Raises:
        SolverError: options of another solver (DDP has no such stage).
    """
    if isinstance(options, InteriorPointOptions):
        return interior_point.collision_free_box_start(problem, options, compiled)
    if isinstance(options, ShootingOptions):
        return shooting.collision_free_box_start(problem, options, compiled)
    raise SolverError(f"options must be ShootingOptions or InteriorPointOptions, got {type(options).__name__}")
