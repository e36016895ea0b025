"""A guess for the solvers (states and pair torques to start from): its checks and its repair.

A guess can be a neighbouring drop's optimum, a network's prediction, a rollout or a
combination of trajectories. Its nodes where links overlap deeply are a trap for a
Newton method: inside overlapping shapes the self-collision bounds' gradients do not
lead out (``collision_constraints``), and a method without a restoration phase (the
Riccati interior point) fails there in its line search. ``repaired`` gives such nodes
another state, one known to be collision-free: x0's (the drop's pose, which the
problems refuse in collision) or a solution's.
"""

from __future__ import annotations

import numpy as np

from cheetah_ocp.exceptions import SolverError
from cheetah_ocp.ocp_functions import ocp_functions
from cheetah_ocp.problem import JOINT_ANGLES, Problem

Guess = tuple[np.ndarray, np.ndarray]


def checked_guess(problem: Problem, guess: Guess) -> Guess:
    """Float copies of a guess's states (N+1, 10) [rad, rad/s] and pair torques (N, 4) [N m].

    Raises:
        SolverError: wrong shapes, or non-finite values.
    """
    N, nx, nu = problem.N, problem.nx, problem.nu
    xs, us = (np.array(a, dtype=float) for a in guess)
    if xs.shape != (N + 1, nx) or us.shape != (N, nu):
        raise SolverError(f"warm start must be xs ({N + 1}, {nx}) and us ({N}, {nu}), "
                          f"got {xs.shape} and {us.shape}")
    if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(us))):
        raise SolverError("warm start holds non-finite values")
    return xs, us


def repaired(problem: Problem, xs: np.ndarray, fallback: np.ndarray, depth: float = 0.0,
             box: bool = False, compiled: bool = True) -> tuple[np.ndarray, int]:
    """States whose nodes in deep self-collision take the fallback's state.

    A node is repaired when one of its self-collision margins (``ocp_functions``: the
    bound on the links' distance less the clearance) is below ``-depth`` [m], or, with
    ``box``, when its joint angles leave the problem's box. Problems without the
    self-collision constraint check only the box.

    Args:
        problem: the drop.
        xs: states (N+1, 10) [rad, rad/s].
        fallback: the states that replace them: (N+1, 10), or one state (10,) for all.
        depth: how far below zero a margin may be [m] (>= 0).
        box: repair the nodes outside the joint box too.
        compiled: of the problem's stage functions (shared with the solves).

    Returns:
        The repaired copy of xs, and how many nodes were repaired.
    """
    joints = xs[:, JOINT_ANGLES]
    bad = np.zeros(len(xs), dtype=bool)
    if box:
        lim = problem.limits
        bad |= np.any((joints < lim.joint_lower) | (joints > lim.joint_upper), axis=1)
    collision = ocp_functions(problem, compiled).collision
    if collision is not None:
        bad |= np.asarray(collision.map(len(xs))(joints.T)).min(axis=0) < -depth
    out = xs.copy()
    out[bad] = np.broadcast_to(fallback, xs.shape)[bad]
    return out, int(bad.sum())
