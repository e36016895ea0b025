"""One entry to the solvers of the multiple-shooting NLP, chosen by the type of their options.

``ShootingOptions`` solve with Ipopt or FATROP (``shooting``), ``InteriorPointOptions``
with the Riccati interior point (``interior_point``), ``DDPOptions`` by DDP (``ddp``);
the CLI, the multi-start and the benchmarks call this instead of choosing themselves.
The options go into the solution's ``stats["options"]`` (and so into a saved file's meta).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cheetah_ocp.ddp import DDPOptions, solve_ddp
from cheetah_ocp.exceptions import SolverError
from cheetah_ocp.interior_point import InteriorPointOptions, solve_interior_point
from cheetah_ocp.problem import Problem
from cheetah_ocp.shooting import ShootingOptions, solve_shooting
from cheetah_ocp.trajectory import Solution

SolverOptions = ShootingOptions | InteriorPointOptions | DDPOptions


def solve(problem: Problem, options: SolverOptions, guess: tuple[np.ndarray, np.ndarray] | None = None,
          duals: tuple[np.ndarray, ...] | None = None, compiled: bool = True) -> Solution:
    """Solve a drop with the solver the options are of.

    Args:
        problem: the drop.
        options: ``ShootingOptions`` (Ipopt, FATROP), ``InteriorPointOptions`` or ``DDPOptions``.
        guess: states (N+1, 10) [rad, rad/s] and pair torques (N, 4) [N m] to start from;
            the solver's cold start when None.
        duals: ``Solution.duals`` of an earlier solve of the same solver (not DDP's).
        compiled: compile the stage functions (cached on disk).

    Returns:
        The solver's ``Solution``, its options in ``stats["options"]``.

    Raises:
        SolverError: options of another type, a bad guess or duals (or duals for DDP), options
            the backend refuses.
        SolverFailedError: Ipopt or FATROP raised an error and returned no solution.
    """
    if isinstance(options, InteriorPointOptions):
        solution = solve_interior_point(problem, options, guess=guess, duals=duals, compiled=compiled)
    elif isinstance(options, DDPOptions):
        if duals is not None:
            raise SolverError("DDP takes no multipliers (duals)")
        solution = solve_ddp(problem, options, guess=guess, compiled=compiled)
    elif isinstance(options, ShootingOptions):
        solution = solve_shooting(problem, options, guess=guess, duals=duals, compiled=compiled)
    else:
        raise SolverError(f"options must be ShootingOptions, InteriorPointOptions or DDPOptions, "
                          f"got {type(options).__name__}")
    return dataclasses.replace(solution, stats={**solution.stats, "options": dataclasses.asdict(options)})
