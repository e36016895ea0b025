"""Several starts for one drop, and the best optimum they reach.

The falling-cat problem with the self-collision constraint has many local optima
(the legs can pass each other in several orders); Ipopt reaches one per start.
``solve_multistart`` solves from the default start and from random collision-free
starts, with Ipopt or the Riccati interior point, and returns the converged solution
of lowest cost, with every start's result in its ``stats``. Measured on the +-90 deg drops (docs/solver.md): with seed
0, of four random starts one found an optimum 12 % below the default start's at +90
deg (landing +3.61 deg against +4.39); with seed 1 none of eight did. At -90 deg the
default start had reached the best optimum found.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cheetah_ocp.collision import collision_checker
from cheetah_ocp.exceptions import SolverError
from cheetah_ocp.interior_point import InteriorPointOptions
from cheetah_ocp.ocp_functions import ocp_functions
from cheetah_ocp.problem import JOINT_ANGLES, Problem
from cheetah_ocp.shooting import ShootingOptions
from cheetah_ocp.solvers import solve
from cheetah_ocp.trajectory import Solution


def random_starts(problem: Problem, count: int, seed: int = 0, clearance: float = 0.006,
                  torque_fraction: float = 0.1, max_draws: int = 2000,
                  compiled: bool = True) -> list[tuple[np.ndarray, np.ndarray]]:
    """Random dynamically feasible, collision-free guesses for a drop.

    Each is the rollout (the problem's RK4 step) of smooth random torques, three
    sinusoids over the horizon per joint pair of amplitudes up to ``torque_fraction``
    of the bounds (so within the bounds for fractions up to 1/3); rollouts that leave
    the joint box or bring two links closer than ``clearance`` at one of every 10th
    node (coal) are drawn again. They are starts, not feasible points of the
    self-collision constraint, which is conservative.

    Args:
        problem: the drop.
        count: number of guesses.
        seed: of the random generator.
        clearance: distance the guesses keep between links [m].
        torque_fraction: amplitude of each sinusoid, as a fraction of the torque bounds.
        max_draws: give up after this many rollouts.
        compiled: of the problem's stage functions (``ocp_functions.ocp_functions``, shared
            with the solves), whose RK4 step rolls the torques out.

    Returns:
        ``count`` pairs of states (N+1, 10) [rad, rad/s] and pair torques (N, 4) [N m].

    Raises:
        SolverError: fewer than ``count`` acceptable rollouts in ``max_draws``, or a
            ``torque_fraction`` outside (0, 1/3].
    """
    if not 0.0 < torque_fraction <= 1.0 / 3.0:
        raise SolverError(f"torque_fraction must be in (0, 1/3] (three sinusoids stay within the bounds), "
                          f"got {torque_fraction}")
    rng = np.random.default_rng(seed)
    rollout = ocp_functions(problem, compiled).step.mapaccum(problem.N)
    checker = collision_checker(problem.model.urdf)
    t = problem.times[:-1, None]
    lim = problem.limits
    starts: list[tuple[np.ndarray, np.ndarray]] = []
    for _ in range(max_draws):
        if len(starts) == count:
            return starts
        us = sum(rng.uniform(-torque_fraction, torque_fraction, (1, 4)) * lim.torque
                 * np.sin(2 * np.pi * (k + 1) * t / problem.horizon + rng.uniform(0, 2 * np.pi, (1, 4)))
                 for k in range(3))
        xs = np.vstack([problem.x0, np.asarray(rollout(problem.x0, us.T)).T])
        joints = xs[:, JOINT_ANGLES]
        if np.any(joints < lim.joint_lower) or np.any(joints > lim.joint_upper):
            continue
        if min(checker.min_distance(q) for q in joints[::10]) < clearance:
            continue
        starts.append((xs, us))
    if len(starts) < count:
        raise SolverError(f"only {len(starts)} of {count} random starts kept the joint box and "
                          f"{1e3 * clearance:g} mm clearance in {max_draws} draws")
    return starts


def solve_multistart(problem: Problem, starts: int = 4, seed: int = 0,
                     options: ShootingOptions | InteriorPointOptions | None = None,
                     compiled: bool = True) -> Solution:
    """Solve a drop from the default start and ``starts`` random ones; keep the best optimum.

    Args:
        problem: the drop.
        starts: number of random starts besides the default one (``random_starts``).
        seed: of the random starts.
        options: of every solve: ``ShootingOptions`` (Ipopt or FATROP, the default) or
            ``InteriorPointOptions`` (the Riccati interior point).
        compiled: compile the stage functions (cached on disk).

    Returns:
        The converged solution of lowest cost (the lowest-cost one, not converged, when
        none converged); ``solve_time`` and ``iterations`` add up all solves, and
        ``stats["starts"]`` lists each start's cost, final pitch [deg] and status.
    """
    options = options if options is not None else ShootingOptions()
    # The interior point starts a guess at mu_warm, meant for a neighbour's optimum; a random
    # rollout is none: it starts at mu_init (measured on the +90 deg drop, seed 0: at a small
    # weight, 1e-3, two of four random starts ended in line-search failures; at mu_init none did).
    random_options = (dataclasses.replace(options, mu_warm=options.mu_init)
                      if isinstance(options, InteriorPointOptions) else options)
    solutions = [solve(problem, options, compiled=compiled)]
    solutions += [solve(problem, random_options, guess=guess, compiled=compiled)
                  for guess in random_starts(problem, starts, seed, compiled=compiled)]
    converged = [s for s in solutions if s.converged]
    best = min(converged or solutions, key=lambda s: s.cost)
    summary = [{"start": "default" if i == 0 else f"random {i}", "cost": s.cost, "converged": s.converged,
                "status": s.status, "final_pitch_deg": float(np.rad2deg(s.final_pitch)),
                "iterations": s.iterations, "solve_time_s": s.solve_time}
               for i, s in enumerate(solutions)]
    return dataclasses.replace(best, solve_time=sum(s.solve_time for s in solutions),
                               iterations=sum(s.iterations for s in solutions),
                               stats={**best.stats, "starts": summary})
